"""One semi-implicit MPS time step (docs/model.md, The equations) on Taichi fields.

``MPSSolver.step()`` reads like the algorithm:

1. bin particles and build the neighbour list (with a skin, valid at r and r*);
2. predictor u* = u + dt (nu lap u + g), r* = r + dt u*; the dam follows its prescribed motion;
3. number density n*, divergence of u*, F vector and free-surface flags at r*;
4. assemble and solve the mixed-source PPE (eq. 7) by PCG (SSOR, multigrid or Jacobi);
5. corrector u = u* - dt/rho grad P, r = r* + dt (u - u*); collisions; the dam's sealed slot; escapes;
   measures.

Stages a scene does not need (dam motion, probes, discharge) are compiled out with
``ti.static`` flags; ``stage_names`` lists what a scene runs.
"""

import math
import time

import numpy as np
import taichi as ti

from taichi_mps.case import F32_MIN_TOL, Case, CaseError
from taichi_mps.core.dam import DamMotion
from taichi_mps.core.geometry import Particles, build_particles, hydrostatic_pressure, wall_normals
from taichi_mps.core.grid import SCAN_BLOCK, NeighbourGrid, default_capacity
from taichi_mps.core.kinds import DUMMY, FLUID, WALL
from taichi_mps.core.constants import VISCOUS_SAFETY, Constants
from taichi_mps.core.operators import w_ti
from taichi_mps.core.pcg import PCG

# layout of the per-step measures field
(S_UMAX, S_NSURF, S_NFLUID, S_ESCAPED, S_NAN_IDX, S_NAN_STAGE, S_NDOWN, S_FLUX, S_NROWS, S_DISP, S_NACTIVE,
 S_PMAX, S_NDSUM) = range(13)
N_STATS = 13
NAN_STAGES = {1: "predictor", 2: "pressure", 3: "corrector"}
BIG = 2 ** 30
SERIAL_LIMIT = 60000
TIMED_STAGES = ("neighbours", "predictor", "density_surface", "ppe_assemble", "ppe_solve", "corrector", "probes")
CORR_DET_MIN = 0.2      # 'corrected' gradient: least det of the normalised correction matrix
PRESSURE_CAUSE = 10.0     # a stopping run whose largest |p| passes this x rho g H is reported as a pressure runaway


class SimulationError(RuntimeError):
    """The run cannot go on (NaN/Inf, Courant limit, capacity overflow)."""


# a pair loop compares |r|^2 with re^2 R2_MARGIN before taking the square root: the margin lies far above
# the root's rounding (f32 included), so the exact test r < re that follows decides as it did alone
R2_MARGIN = 1.0 + 1e-5


@ti.func
def _add(a, b):
    return a + b


@ti.data_oriented
class MPSSolver:
    def __init__(self, case: Case, particles: Particles | None = None, serial: bool | None = None):
        if ti.lang.impl.get_runtime().prog is None:
            # nothing started Taichi yet: the CPU in the case's precision (taichi_mps.init chooses another)
            from taichi_mps.core.backend import init_taichi
            init_taichi("cpu", None, case.solver.precision)
        self.case = case
        self.dim = case.domain.dim
        self.l0 = case.domain.l0
        self.real = ti.f64 if case.solver.precision == "f64" else ti.f32
        self.np_real = np.float64 if self.real == ti.f64 else np.float32
        self.parts = particles if particles is not None else build_particles(case)
        self.n = N = self.parts.n
        self.n_fluid = self.parts.count(FLUID)
        cfg = ti.lang.impl.current_cfg()
        on_cpu = cfg.arch in (ti.x64, ti.arm64)
        # serial loops on the CPU below SERIAL_LIMIT particles: there each parallel task costs more in
        # thread-pool wake-ups than its arithmetic (measured: docs/performance.md). The PCG runs serially on
        # every CPU (SSOR sweeps are sequential and beat parallel Jacobi), in parallel elsewhere.
        if serial is None and case.solver.loops != "auto":
            serial = case.solver.loops == "serial"
        self.serial = (on_cpu and N < SERIAL_LIMIT) if serial is None else bool(serial)
        # the PCG in one serial kernel on every CPU: its parallel mode (one task per loop, per colour of
        # a multigrid sweep) costs more in task launches than a second core gives (docs/performance.md)
        self.serial_cg = on_cpu if serial is None else bool(serial)
        self.const = Constants.of(case)
        self._check_case()
        self.dam = DamMotion(case.dam.T, case.zdd) if self.const.has_dam else None
        self._allocate_state()
        cap = self._build_grid()
        self._build_pressure_solver(cap)
        self._build_probes()
        self._set_initial_state(from_case=particles is None)

    def _check_case(self):
        """Refuse settings the step cannot run with (f32 tolerance floor, explicit viscosity limit)."""
        case, k = self.case, self.const
        d, fl = case.domain, case.fluid
        if case.solver.precision == "f32" and case.solver.cg_tol < F32_MIN_TOL:
            raise CaseError(f"solver.cg_tol = {case.solver.cg_tol} with solver.precision = 'f32': "
                            f"expected >= 1e-6 (f32 cannot reach a smaller relative residual)")
        if case.time.adaptive:
            if min(k.dt_viscous, k.dt_body) < case.time.dt_min:
                raise CaseError(
                    f"fluid.nu = {fl.nu} (+ the artificial viscosity, {k.nu_art:.3g} m^2/s, model.artificial_viscosity[_scaled]): explicit viscosity "
                    f"at l0 = {d.l0} needs dt <= {k.dt_viscous:.3g} s, below time.dt_min = {case.time.dt_min}; "
                    f"lower the viscosity, raise domain.l0 or lower time.dt_min")
        elif case.time.dt >= k.dt_viscous / VISCOUS_SAFETY:
            raise CaseError(f"time.dt = {case.time.dt}: explicit viscosity needs dt < l0^2/(2 D nu) = "
                            f"{k.dt_viscous / VISCOUS_SAFETY:.3g} s (fluid.nu = {fl.nu} at l0 = {d.l0}); lower time.dt "
                            f"below that or set time.adaptive = true (dt then stays below {VISCOUS_SAFETY:g} x that limit)")

    def _allocate_state(self):
        """The particle state: one field per quantity, N particles."""
        D, N, real = self.dim, self.n, self.real
        self.x = ti.Vector.field(D, real, N)
        self.v = ti.Vector.field(D, real, N)
        self.vstar = ti.Vector.field(D, real, N)
        self.x0 = ti.Vector.field(D, real, N)
        self.p = ti.field(real, N)
        self.nd = ti.field(real, N)
        self.div = ti.field(real, N)
        self.fnorm = ti.field(real, N)
        self.kind = ti.field(ti.i32, N)
        self.is_dam = ti.field(ti.i32, N)
        self.active = ti.field(ti.i32, N)
        self.surf = ti.field(ti.i32, N)
        # model.surface_interior_min: the interior fluid neighbours of each particle (second flagging pass)
        self.n_interior = ti.field(ti.i32, N if self.const.interior_min > 0 else 1)
        self.cav = ti.field(ti.i32, N)        # 1: a pressure unknown whose solved P < 0, set to P = 0
        # model.surface_pressure = 'lagged' or 'normal': the Dirichlet value of each free-surface fluid particle
        self.p_surf = ti.field(real, N if self.const.surface_lagged else 1)
        self.p_th = ti.field(real, N)         # quasi-compressible: the pressure P^n of the equation of state
        # model.bulk_relaxation > 0: the bulk viscous stress s^n = Q^n - P^n each particle carries
        self.p_visc = ti.field(real, N if self.const.bulk_relax > 0.0 else 1)
        # the density term's share gamma (dt div u* + dn/n0) of the row's source: used only when the
        # equation of state does not remember it (model.density_memory = false)
        self.p_dens = ti.field(real, 1 if self.const.density_memory else N)
        self.div_left = ti.field(real, N)     # div u at the corrected positions, end of the last step (beta < 1)
        # model.entry_relaxation < 1: whether each particle was a free-surface (Dirichlet) particle at the
        # last step, and the divergence it may still carry since it left the surface
        ne = N if self.const.entry_relax < 1.0 else 1
        self.was_free = ti.field(ti.i32, ne)
        self.div_carry = ti.field(real, ne)
        self.dv = ti.Vector.field(D, real, N)
        # model.wall_divergence = 'normal': each wall particle's inward normal (geometry.wall_normals)
        self.wnrm = ti.Vector.field(D, real, N if self.const.wall_div_normal else 1)
        # model.wall_divergence = 'slip': each wall particle's slip velocity, its fluid neighbours' mean u* along the wall
        self.wslip = ti.Vector.field(D, real, N if self.const.wall_div_slip else 1)

    def _build_grid(self):
        """The escape box and the neighbour grid; returns the neighbour capacity per particle."""
        case, k, D, N, real = self.case, self.const, self.dim, self.n, self.real
        d = case.domain
        lo, hi = case.tank_box()
        nl = d.wall_layers + d.dummy_layers
        margin = (nl + d.escape_margin + 2) * d.l0
        self.box_lo = np.array(lo) - (d.escape_margin * d.l0 + nl * d.l0)
        self.box_hi = np.array(hi) + (d.escape_margin * d.l0 + nl * d.l0)
        self.box_hi[1] = d.ceiling * hi[1]        # open top: splashes above the walls fall back in
        # every radius a pair sum uses (the 'sqrt' gradient's re_grad included), plus the skin: a list
        # reused while no particle has moved half the skin still holds every pair within those radii
        self.half_skin = 0.5 * case.solver.skin * d.l0
        self.list_valid = False       # the neighbour list may be reused (see step)
        self.nd_mean0 = None          # mean n*/n0 of the fluid at the first step (volume check)
        self.n_built = 0              # active particles when the list was built (host copy)
        cap = case.solver.max_neighbours or default_capacity(D, k.cutoff_l0)
        grid_hi = np.array(hi) + margin
        grid_hi[1] = self.box_hi[1] + margin
        self.grid = NeighbourGrid(D, N, np.array(lo) - margin, grid_hi,
                                  k.cutoff_l0 * d.l0, cap, real, self.serial)
        self.box_lo_v = ti.Vector(list(self.box_lo), dt=real)
        self.box_hi_v = ti.Vector(list(self.box_hi), dt=real)
        return cap

    def _build_pressure_solver(self, cap):
        """The PCG of the PPE and the row numbering."""
        case, N, real = self.case, self.n, self.real
        pre = case.solver.preconditioner
        if pre == "auto":
            pre = "ssor" if self.serial_cg else "jacobi"
        if pre in ("ssor", "dilu") and not self.serial_cg:
            raise CaseError(f"solver.preconditioner = {pre!r}: expected 'jacobi', 'mg' or 'auto' on this backend, "
                            "since its sweeps are sequential and run on the CPU only")
        n_rows_max = int((self.parts.kind != DUMMY).sum())    # dummies never get a PPE row
        self.pcg = PCG(n_rows_max, cap, real, self.serial_cg, case.solver.cg_tol, case.solver.cg_max_iter,
                       case.solver.cg_check_every, pre, case.solver.ssor_omega,
                       cells=(self.dim, self.grid.dims), ilu_alpha=case.solver.ilu_alpha)
        self.row_of = ti.field(ti.i32, N)
        self.part_of = ti.field(ti.i32, N)
        self.row_room = ti.field(ti.i32, N)          # non-dummy neighbours within re_lap: a row's entries
        self.fluid_near = ti.field(ti.i32, N)        # fluid neighbours within re_lap
        # the order the PPE rows are numbered in: by height, then x (re-sorted every reorder_every steps)
        self.order = ti.field(ti.i32, N)
        self.order.from_numpy(np.arange(N, dtype=np.int32))
        # parallel loops: the rows and matrix entries of each block of `order` before it (a prefix sum)
        self.row_block = ti.Vector.field(2, ti.i32, 1 if self.serial else (N + SCAN_BLOCK - 1) // SCAN_BLOCK)
        self.reorder_every = case.solver.reorder_every if self.pcg.ssor else 0

    def _build_probes(self):
        """Probe positions, sensor faces, and the one field of the step's measures."""
        case, D, real = self.case, self.dim, self.real
        n_pr = max(1, len(case.probes))
        self.probe_x = ti.Vector.field(D, real, n_pr)
        # the step's measures and, after them, the probes' pressures and nearest-fluid distances:
        # one field, so the host reads a step's results in one transfer
        self.n_pr = n_pr
        self.stats = ti.field(real, N_STATS + 2 * n_pr)
        if self.const.has_probes:
            self.probe_x.from_numpy(np.array([p.position for p in case.probes], dtype=self.np_real))
        # sensor probes (probes.size > 0): the face they sit on and their half size
        self.has_sensors = any(p.size > 0 for p in case.probes)
        self.probe_axis = ti.field(ti.i32, n_pr)
        self.probe_half = ti.field(real, n_pr)
        self.probe_plane = ti.field(real, n_pr)
        if self.has_sensors:
            faces = [case.probe_face(p) if p.size > 0 else (0, 0.0) for p in case.probes]
            self.probe_axis.from_numpy(np.array([f[0] for f in faces], np.int32))
            self.probe_plane.from_numpy(np.array([f[1] for f in faces], self.np_real))
            self.probe_half.from_numpy(np.array([0.5 * p.size for p in case.probes], self.np_real))

    def _set_initial_state(self, from_case):
        """Positions (the dam at its final place for T = 0), kinds, the hydrostatic start of the
        quasi-compressible PPE, the clock."""
        case, N = self.case, self.n
        x_init = self.parts.x.astype(np.float64).copy()
        self.x0.from_numpy(x_init.astype(self.np_real))
        act = np.ones(N, np.int32)
        if self.const.has_dam and self.dam.instantaneous:
            # T = 0: the plate is at its final place at t = 0 (only its part in the floor stays)
            x_init[self.parts.is_dam, 1] -= self.dam.zdd
            act[self.parts.is_dam & (x_init[:, 1] < -self.const.sink)] = 0
        self.x.from_numpy(x_init.astype(self.np_real))
        self.kind.from_numpy(self.parts.kind.astype(np.int32))
        if self.const.c_sound > 0.0 and from_case:
            # the quasi-compressible PPE remembers P^n: start from the hydrostatic pressure of each
            # block, rho g (top - y), or the column's fall to it sets off a sound wave
            p0 = hydrostatic_pressure(case, x_init, self.parts.kind)
            self.p.from_numpy(p0.astype(self.np_real))
            self.p_th.from_numpy(p0.astype(self.np_real))
        self.is_dam.from_numpy(self.parts.is_dam.astype(np.int32))
        if self.const.wall_div_normal:
            self.wnrm.from_numpy(wall_normals(case, self.parts).astype(self.np_real))
        self.active.from_numpy(act)
        self.t = 0.0
        self.dt = min(case.time.dt, self.const.dt_viscous, self.const.dt_body) if case.time.adaptive else case.time.dt
        self.steps = 0
        self.stage_times = {k: 0.0 for k in self.stage_names}
        self.last = {}


    # ================================================================== scene
    @property
    def stage_names(self):
        """The stages a step times, in order: the list the bench tables too (each has a lap in step)."""
        return [k for k in TIMED_STAGES if k != "probes" or self.const.has_probes]

    @property
    def stage_work(self):
        """What each timed stage does in this scene (the dam's motion, collisions and discharge ride
        in the predictor and the corrector, so they are not stages of their own)."""
        work = {"neighbours": "binning and the neighbour list", "predictor": "viscosity, gravity, positions",
                "density_surface": "n*, div u*, free surface", "ppe_assemble": "PPE rows",
                "ppe_solve": "PCG", "corrector": "pressure gradient, velocity and position update",
                "probes": "probe and sensor pressures"}
        if self.const.has_dam:
            work["predictor"] += ", dam motion"
            work["corrector"] += ", discharge"
        if self.const.collision:
            work["corrector"] += ", collisions"
        if self.const.dam_seal:
            work["corrector"] += ", sealed slot"
        return {k: work[k] for k in self.stage_names}

    # ================================================================== neighbour sums
    @ti.func
    def nreduce(self, i, re, init, pair: ti.template(), combine: ti.template()):
        """combine(acc, pair(i, j, r_ij, |r_ij|)) over listed neighbours j with |r_ij| < re (j != i):
        the one neighbour loop of the solver."""
        acc = init
        xi = self.x[i]
        # |r_ij|^2 against re^2 first (R2_MARGIN), so the square root is taken only near or inside re
        re2 = re * re * R2_MARGIN
        for k in range(self.grid.count[i]):
            j = self.grid.nbr[i, k]
            rij = self.x[j] - xi
            r2 = rij.norm_sqr()
            if r2 < re2:
                r = ti.sqrt(r2)
                if r < re:
                    acc = combine(acc, pair(i, j, rij, r))
        return acc

    @ti.func
    def nsum(self, i, re, zero, pair: ti.template()):
        """Sum of pair(i, j, r_ij, |r_ij|) over listed neighbours j with |r_ij| < re (j != i)."""
        return self.nreduce(i, re, zero, pair, _add)

    @ti.func
    def nmin(self, i, re, init, pair: ti.template()):
        """Least pair(i, j, r_ij, |r_ij|) over the same neighbours."""
        return self.nreduce(i, re, init, pair, ti.min)

    @ti.func
    def _pair_visc(self, i, j, rij, r):
        """Laplacian of u, eq. (5): 2D/(n0 lambda0) (u_j - u_i) W(r_ij). With the artificial viscosity
        on fluid pairs only, the pair's term already carries its viscosity: (nu + nu_art [j fluid])."""
        res = (self.v[j] - self.v[i]) * w_ti(r, self.const.re_lap)
        if ti.static(self.const.av_fluid_only):
            res *= ti.cast(self.const.nu_phys + (self.const.nu_art if self.kind[j] == FLUID else 0.0), self.real)
        return res

    @ti.func
    def _pair_f(self, i, j, rij, r):
        """F vector, eq. (8): (r_i - r_j) W(r_ij) / r_ij (scaled by D/n0 outside)."""
        return -rij * w_ti(r, self.const.re_n) / r

    @ti.func
    def _pair_dsurf(self, i, j, rij, r):
        """The number density, F (eq. 8), divergence and neighbour-count terms in one pass (within
        re_n): (W, (r_i - r_j) W / r, (u*_j - u*_i).(r_j - r_i) W / r^2, 1), and the counts of
        non-dummy neighbours within re_lap (the room the particle's PPE row needs) and of fluid
        ones (a wall particle with fluid near is a pressure unknown)."""
        res = ti.Vector.zero(self.real, self.dim + 5)
        if r < self.const.re_n:
            w = w_ti(r, self.const.re_n)
            res[0] = w
            for a in ti.static(range(self.dim)):
                res[1 + a] = -rij[a] * w / r
            res[self.dim + 1] = self._relative_velocity(i, j).dot(rij) * w / (r * r)
            res[self.dim + 2] = 1.0
        if self.kind[j] != DUMMY:
            res[self.dim + 3] = 1.0
        if self.kind[j] == FLUID:
            res[self.dim + 4] = 1.0
        return res

    @ti.func
    def _relative_velocity(self, i, j):
        """u*_j - u*_i of the divergence (eq. 4). With model.wall_divergence = 'normal', a pair with a
        wall particle keeps only the component along that wall's inward normal n (j's if j is wall, else
        i's): ((u*_j - u*_i).n) n; with 'fluid', only in a fluid particle's row (i fluid, j wall); with
        'slip', the normal rule except in a wall particle's row with a fluid j, which takes
        u*_j - u*_i - s_i, s_i the water's slip velocity there (_wall_slip). A dam particle sunk below
        the floor has n = +y (set where the plate moves, _predict)."""
        du = self.vstar[j] - self.vstar[i]
        if ti.static(self.const.wall_div_normal):
            w = -1
            if ti.static(self.const.wall_div_fluid_only):
                if self.kind[j] == WALL and self.kind[i] == FLUID:
                    w = j
            else:
                if self.kind[j] == WALL:
                    w = j
                elif self.kind[i] == WALL:
                    w = i
                if ti.static(self.const.wall_div_slip):
                    if self.kind[i] == WALL and self.kind[j] == FLUID:
                        du -= self.wslip[i]
                        w = -1
            if w >= 0:
                nw = self.wnrm[w]
                du = du.dot(nw) * nw
        return du

    @ti.func
    def _pair_slip(self, i, j, rij, r):
        """(W u*_j, W) of a fluid neighbour within re_n (a wall particle's slip velocity)."""
        res = ti.Vector.zero(self.real, self.dim + 1)
        if r < self.const.re_n and self.kind[j] == FLUID:
            w = w_ti(r, self.const.re_n)
            for a in ti.static(range(self.dim)):
                res[a] = w * self.vstar[j][a]
            res[self.dim] = w
        return res

    @ti.func
    def _pair_interior(self, i, j, rij, r):
        """1 for an active fluid neighbour not flagged surface (model.surface_interior_min)."""
        res = 0
        if self.kind[j] == FLUID and self.surf[j] == 0 and self.active[j]:
            res = 1
        return res

    @ti.func
    def _pair_bulk(self, i, j, rij, r):
        """1 for a fluid neighbour off the free surface (model.wall_unknowns = 'bulk')."""
        res = 0
        if self.kind[j] == FLUID and self.surf[j] == 0:
            res = 1
        return res

    @ti.func
    def _pair_pmin(self, i, j, rij, r):
        pm = 1e30
        if self.kind[j] != DUMMY:
            pm = ti.max(self.p[j], 0.0)
        return pm

    # ================================================================== stages
    @ti.func
    def _flag_nan(self, i, stage):
        """Record the first stage that produced a NaN/Inf and the lowest particle index there."""
        if self.stats[S_NAN_STAGE] == 0 or self.stats[S_NAN_STAGE] == stage:
            self.stats[S_NAN_STAGE] = stage
            ti.atomic_min(self.stats[S_NAN_IDX], i)

    @ti.kernel
    def _predict(self, dt_: ti.f64, drop_new_: ti.f64, speed_new_: ti.f64):
        dt = ti.cast(dt_, self.real)    # f64 arguments, computed in the case's precision
        drop_new = ti.cast(drop_new_, self.real)
        speed_new = ti.cast(speed_new_, self.real)
        g = ti.Vector.zero(self.real, self.dim)
        g[1] = -self.const.gravity
        self.stats[S_NAN_IDX] = BIG
        self.stats[S_NAN_STAGE] = 0
        ti.loop_config(serialize=self.serial)
        for i in range(self.n):
            if self.active[i]:
                if self.kind[i] == FLUID:
                    lap = self.const.c_lap * self.nsum(i, self.const.re_lap, ti.Vector.zero(self.real, self.dim),
                                                 self._pair_visc)
                    if ti.static(self.const.av_fluid_only):
                        self.vstar[i] = self.v[i] + dt * (lap + g)
                    else:
                        self.vstar[i] = self.v[i] + dt * (self.const.nu * lap + g)
                    if not all(ti.math.isinf(self.vstar[i]) == 0) or not all(ti.math.isnan(self.vstar[i]) == 0):
                        self._flag_nan(i, 1)
                else:
                    self.vstar[i] = self.v[i]
        ti.loop_config(serialize=self.serial)
        for i in range(self.n):
            if self.active[i]:
                if self.kind[i] == FLUID:
                    self.x[i] += dt * self.vstar[i]
                elif ti.static(self.const.has_dam):
                    if self.is_dam[i]:
                        # dam stage: prescribed motion, exact crest drop (eq. 9)
                        self.x[i][1] = self.x0[i][1] - drop_new
                        vy = -speed_new
                        if self.x[i][1] < 0.0:
                            # sunk below the floor, it stands in for the floor there: its normal,
                            # and with dam.seal its rest
                            if ti.static(self.const.wall_div_normal):
                                if self.kind[i] == WALL:
                                    self.wnrm[i] = ti.Vector.unit(self.dim, 1, self.real)
                            if ti.static(self.const.dam_seal):
                                vy = 0.0
                        self.v[i][1] = vy
                        self.vstar[i][1] = vy
                        if self.x[i][1] < -self.const.sink:
                            self.active[i] = 0

    @ti.func
    def _wall_slip(self):
        """model.wall_divergence = 'slip': s_i = ū - (ū.n) n for each wall particle, ū = sum W u*_j / sum W
        over its fluid neighbours within re_n at r*, n its inward normal (0 with no fluid near): the
        velocity at which the water slides past it, so that its row's divergence reads how the water
        stretches or converges along the wall but not its uniform sliding over the lattice."""
        ti.loop_config(serialize=self.serial)
        for i in range(self.n):
            self.wslip[i] = ti.Vector.zero(self.real, self.dim)
            if self.active[i] and self.grid.wet[i] and self.kind[i] == WALL:
                acc = self.nsum(i, self.const.re_n, ti.Vector.zero(self.real, self.dim + 1), self._pair_slip)
                if acc[self.dim] > 0:
                    u = ti.Vector.zero(self.real, self.dim)
                    for a in ti.static(range(self.dim)):
                        u[a] = acc[a] / acc[self.dim]
                    nw = self.wnrm[i]
                    self.wslip[i] = u - u.dot(nw) * nw

    @ti.kernel
    def _density_surface(self):
        """n*, div u*, |F| and free-surface flags at r* (eq. 8): surface if n* < 0.8 n0, or
        n* < 0.97 n0 and |F| > alpha (eq. 8), or fewer than surface_count x the lattice's neighbours
        within re_n (a close pair alone lifts n* of a spray particle above 0.8 n0). With
        model.entry_relaxation = beta_e an unknown's source divergence is div u* - d_i, d_i the divergence
        carried in from the surface: (1 - beta_e) div u* in its first step off the surface, then
        (1 - beta_e) d_i of the step before."""
        if ti.static(self.const.wall_div_slip):
            self._wall_slip()
        ti.loop_config(serialize=self.serial)
        for i in range(self.n):
            self.surf[i] = 0
            self.cav[i] = 0
            if not (self.active[i] and self.grid.wet[i]):
                # no fluid within two list hops: not a row, nor any row's neighbour (NeighbourGrid.wet)
                self.row_room[i] = 0
                self.fluid_near[i] = 0
                self.nd[i] = 0.0
                self.fnorm[i] = 0.0
                self.div[i] = 0.0
            else:
                acc = self.nsum(i, self.const.re_pass, ti.Vector.zero(self.real, self.dim + 5), self._pair_dsurf)
                self.row_room[i] = ti.cast(acc[self.dim + 3], ti.i32)
                self.fluid_near[i] = ti.cast(acc[self.dim + 4], ti.i32)
                ni = acc[0]
                f = ti.Vector.zero(self.real, self.dim)
                for a in ti.static(range(self.dim)):
                    f[a] = self.const.c_grad * acc[1 + a]
                self.nd[i] = ni
                self.fnorm[i] = f.norm()
                self.div[i] = self.const.c_grad * acc[self.dim + 1]
                if ti.static(self.const.div_relax < 1.0):
                    self.div[i] -= (1.0 - self.const.div_relax) * self.div_left[i]
                s = 0
                if ti.static(self.const.count_low > 0):
                    if acc[self.dim + 2] < self.const.count_low:
                        s = 1
                if ni < self.const.n_low:
                    s = 1
                elif ni < self.const.n_high and self.fnorm[i] > self.const.alpha:
                    s = 1
                self.surf[i] = s
        if ti.static(self.const.interior_min > 0):
            # second pass on the first pass's flags: a fluid particle with too few interior fluid
            # neighbours (a film or clump a few particles thick) is surface too
            ti.loop_config(serialize=self.serial)
            for i in range(self.n):
                if self.active[i] and self.kind[i] == FLUID and self.surf[i] == 0:
                    self.n_interior[i] = self.nsum(i, self.const.re_n, 0, self._pair_interior)
            ti.loop_config(serialize=self.serial)
            for i in range(self.n):
                if self.active[i] and self.kind[i] == FLUID and self.surf[i] == 0:
                    if self.n_interior[i] < self.const.interior_min:
                        self.surf[i] = 1
        if ti.static(self.const.entry_relax < 1.0):
            # a fluid particle that has just left the free surface carries the divergence of the steps it
            # spent at P = 0; its source removes the fraction beta_e of that a step, not all of it at once
            # (which is a one-step water hammer against neighbours that are mostly at P = 0 themselves)
            ti.loop_config(serialize=self.serial)
            for i in range(self.n):
                if self.active[i] and self.kind[i] == FLUID:
                    if self.surf[i] == 0:
                        if self.was_free[i]:
                            self.div_carry[i] = (1.0 - self.const.entry_relax) * self.div[i]
                        else:
                            self.div_carry[i] *= 1.0 - self.const.entry_relax
                        self.div[i] -= self.div_carry[i]
                    else:
                        self.div_carry[i] = 0.0
                    self.was_free[i] = self.surf[i]

    @ti.kernel
    def _assemble(self, dt_: ti.f64):
        """Rows of the sign-flipped mixed-source PPE, eq. (7):
        -lap P_i = -(1-gamma) rho/dt div u*_i + gamma rho/dt^2 (n*_i - n0)/n0,
        Dirichlet on surface particles (P = 0, or P_s with surface_pressure = 'lagged' or 'normal', whose w P_s
        joins the neighbours' right-hand side); dummies take no part. With model.wall_pressure =
        'neumann' a wall row is instead sum_j w_ij (P_i - P_j) = rho sum_j w_ij g.(r_i - r_j) over the same
        neighbours (dP/dn = rho g.n at a wall at rest), without the quasi-compressible memory."""
        dt = ti.cast(dt_, self.real)    # f64 arguments, computed in the case's precision
        ti.loop_config(serialize=self.serial)
        for i in range(self.n):
            unk = 0
            dirichlet = self.surf[i]
            if ti.static(self.const.spp):
                if self.kind[i] == FLUID:
                    dirichlet = 0           # free-surface fluid is solved for, against its space potential particle
            if self.active[i] and dirichlet == 0 and self.cav[i] == 0:
                if self.kind[i] == FLUID:
                    unk = 1
                elif self.kind[i] == WALL:
                    if self.fluid_near[i] > 0:
                        unk = 1
                        if ti.static(self.const.wall_bulk):     # only fluid off the free surface counts
                            if self.nsum(i, self.const.re_pass, 0, self._pair_bulk) == 0:
                                unk = 0
            self.row_of[i] = unk
            if ti.static(self.pcg.has_mg):
                self.row_of[i] = -2 if unk else -1      # -2: an unknown not yet numbered
        if ti.static(self.pcg.has_mg):
            self._number_rows_by_cell()
        else:
            self._number_rows_in_order()
        if ti.static(self.const.surface_lagged):
            # the zero of the pressure half a spacing beyond a surface particle: P_s = (l0/2) max(0, -e.grad P),
            # e = +y, or its outward normal F/|F| with surface_pressure = 'normal' (+y where F = 0),
            # its own gradient of the last step's pressures at r* (after the numbering: the corrected
            # gradients ask which neighbours are rows)
            ti.loop_config(serialize=self.serial)
            for i in range(self.n):
                ps = 0.0
                if self.active[i] and self.kind[i] == FLUID and self.surf[i] == 1 and self.cav[i] == 0:
                    if ti.static(not self.const.spp):
                        g = self._grad_p(i)
                        dn = g[1]
                        if ti.static(self.const.surface_normal):
                            e, has = self._outward_normal(i)
                            if has:
                                dn = e.dot(g)
                        ps = 0.5 * self.l0 * ti.max(0.0, -dn)
                self.p_surf[i] = ps
        rho, g = self.const.rho, self.const.gamma
        ti.loop_config(serialize=self.serial)
        for r in range(self.pcg.nrows[None]):
            i = self.part_of[r]
            xi = self.x[i]
            diag = 0.0
            known = 0.0                 # sum of w P_j over the Dirichlet neighbours (surface_pressure 'lagged' or 'normal')
            lo = self.pcg.beg[r]
            up = self.pcg.uend[r]
            near_surface = 0
            hydro = 0.0                 # sum w g.(r_i - r_j) of a wall row (model.wall_pressure = 'neumann')
            re2 = ti.static(max(self.const.re_n, self.const.re_lap) ** 2 * R2_MARGIN)
            for k in range(self.grid.count[i]):
                j = self.grid.nbr[i, k]
                d2 = (self.x[j] - xi).norm_sqr()
                if d2 < re2 and self.kind[j] != DUMMY and self.active[j]:
                    dist = ti.sqrt(d2)
                    if dist < self.const.re_n and self.surf[j] == 1:
                        near_surface = 1
                    if dist < self.const.re_lap:
                        # a participating neighbour: an unknown, or Dirichlet (surface: P = 0 or P_s);
                        # walls that are neither (no fluid near) are left out like dummies
                        rj = self.row_of[j]
                        if rj >= 0 or self.surf[j] == 1 or self.cav[j] == 1:
                            w = self.const.c_lap * w_ti(dist, self.const.re_lap)
                            diag += w
                            if ti.static(self.const.wall_neumann):
                                hydro += w * (self.const.gravity * (self.x[j][1] - xi[1]))
                            if ti.static(self.const.surface_lagged):
                                if rj < 0:
                                    known += w * self.p_surf[j]
                            if rj >= 0 and rj < r:           # lower entries from the front
                                self.pcg.col[lo] = rj
                                self.pcg.val[lo] = -w
                                lo += 1
                            elif rj > r:                     # upper entries from the back
                                up -= 1
                                self.pcg.col[up] = rj
                                self.pcg.val[up] = -w
            self.pcg.nlo[r] = lo - self.pcg.beg[r]
            self.pcg.ubeg[r] = up
            gi = g
            if self.kind[i] == WALL:
                gi = self.const.wall_gamma
            dn = self.nd[i] - self.const.n0
            if ti.static(self.const.density_compression_only):
                dn = ti.max(dn, 0.0)
            if ti.static(self.const.density_interior):
                if near_surface:
                    dn = ti.max(dn, 0.0)
            if ti.static(self.const.spp):
                deficit = self.const.n0 - self.nd[i]
                if self.kind[i] == FLUID and deficit > 0.0:
                    # space potential particle: one neighbour at P = 0 of weight n0 - n*_i fills the missing
                    # number density (a Dirichlet term on the diagonal); a deficit is missing neighbours,
                    # not expansion, so it leaves the density term
                    diag += self.const.c_lap * self.const.spp_weight * deficit
                    dn = ti.max(dn, 0.0)
            self.pcg.diag[r] = diag * (1.0 + 1e-12)
            isolated = diag == 0.0        # no neighbour takes part (e.g. a particle pushed into a wall): P = 0
            src = (1.0 - gi) * rho / dt * self.div[i] - gi * rho / (dt * dt) * dn / self.const.n0
            self.pcg.b[r] = -src + known
            memory = 1
            if ti.static(self.const.wall_neumann):
                if self.kind[i] == WALL:
                    # sum w (P_i - P_j) = rho sum w g.(r_i - r_j), g = (0, -g): hydrostatic through the wall
                    self.pcg.b[r] = rho * hydro + known
                    memory = 0
            if ti.static(not self.const.density_memory):
                self.p_dens[i] = 0.0 if isolated else gi * (dt * self.div[i] + dn / self.const.n0)
            if ti.static(self.const.c_sound > 0.0):
                if memory:
                    # quasi-compressibility: (Q - P^n)/((1 + kappa) (c dt)^2) joins the sign-flipped row,
                    # Q = P + kappa (P - P^n) the corrector's pressure, kappa = l/(c dt) its bulk viscosity
                    gain, ref = self._bulk_terms(i, dt)
                    kc = 1.0 / (gain * self.const.c_sound * self.const.c_sound * dt * dt)
                    self.pcg.diag[r] += kc
                    self.pcg.b[r] += kc * ref
            if isolated:
                self.pcg.diag[r] = 1.0
                self.pcg.b[r] = 0.0
            self.pcg.x[r] = ti.max(self.p[i], 0.0) if ti.static(self.const.zero_negative) else self.p[i]

    @ti.func
    def _take_row(self, i, m, seg):
        """Particle i is row m; its segment of the matrix arrays starts at seg, with room for every
        listed neighbour. Returns where the next row's segment starts."""
        self.row_of[i] = m
        self.part_of[m] = i
        self.pcg.beg[m] = seg
        self.pcg.uend[m] = seg + self.row_room[i]
        return seg + self.row_room[i]

    @ti.func
    def _number_span(self, k0, k1, m0, seg0):
        """Number the unknowns among order[k0:k1] as rows m0, m0 + 1, ... with matrix segments from
        seg0 on; the others get no row. Returns the next free row."""
        m = m0
        seg = seg0
        for k in range(k0, k1):
            i = self.order[k]
            if self.row_of[i] > 0:
                seg = self._take_row(i, m, seg)
                m += 1
            else:
                self.row_of[i] = -1
        return m

    @ti.func
    def _number_rows_in_order(self):
        """Rows in the order of ``order`` (by height, then x: what SSOR needs). With serial loops one
        sequential pass; with parallel loops the same numbering from a prefix sum over blocks of
        ``order`` (each block's rows and entries in parallel, the block totals in one short task)."""
        if ti.static(self.serial):
            ti.loop_config(serialize=True)
            for _ in range(1):
                m = self._number_span(0, self.n, 0, 0)
                self.pcg.nrows[None] = m
                self.stats[S_NROWS] = m
        else:
            nb = ti.static((self.n + SCAN_BLOCK - 1) // SCAN_BLOCK)
            for b in range(nb):
                m = 0
                seg = 0
                for k in range(b * SCAN_BLOCK, ti.min(self.n, (b + 1) * SCAN_BLOCK)):
                    i = self.order[k]
                    if self.row_of[i] > 0:
                        m += 1
                        seg += self.row_room[i]
                self.row_block[b] = ti.Vector([m, seg])
            for _ in range(1):
                m = 0
                seg = 0
                for b in range(nb):
                    t = self.row_block[b]
                    self.row_block[b] = ti.Vector([m, seg])
                    m += t[0]
                    seg += t[1]
                self.pcg.nrows[None] = m
                self.stats[S_NROWS] = m
            for b in range(nb):
                k0 = b * SCAN_BLOCK
                self._number_span(k0, ti.min(self.n, k0 + SCAN_BLOCK), self.row_block[b][0], self.row_block[b][1])

    @ti.func
    def _number_rows_by_cell(self):
        """Rows in the multigrid's colour order: by the colour of the particle's neighbour-grid cell
        (at the list's build), then the cell, then the grid's order within it. Parallel over cells,
        with prefix sums for where each cell's rows and matrix entries start. A row's entries lie in
        adjacent cells: neighbours within re_lap now were within re_lap + skin, one cell, at the build."""
        mg, grid = self.pcg.mg, self.grid
        ti.loop_config(serialize=self.serial)
        for c in range(grid.n_cells):
            cnt = 0
            room = 0
            for s in range(grid.cell_start[c], grid.cell_start[c + 1]):
                i = grid.sorted[s]
                if self.row_of[i] == -2:
                    cnt += 1
                    room += self.row_room[i]
            mg.cnt[c] = cnt
            mg.room[c] = room
        mg.scan_rows()
        ti.loop_config(serialize=self.serial)
        for k in range(mg.cbeg[0, mg.NC]):
            c = mg.act[k]
            m = mg.rbeg[c]
            seg = mg.sbeg[c]
            v = mg._coords(1, c)
            for s in range(grid.cell_start[c], grid.cell_start[c + 1]):
                i = grid.sorted[s]
                if self.row_of[i] == -2:
                    seg = self._take_row(i, m, seg)
                    mg.agg[m] = c
                    mg.agg_v[m] = v
                    m += 1
        for _ in range(1):
            self.pcg.nrows[None] = mg.total_rows[None]
            self.stats[S_NROWS] = mg.total_rows[None]

    @ti.kernel
    def _mark_tension(self) -> ti.i32:
        """model.negative_pressure = 'zero': the unknowns whose solved P < 0 become P = 0 (Dirichlet)
        for the re-solve; returns how many."""
        cnt = 0
        for r in range(self.pcg.nrows[None]):
            if self.pcg.x[r] < 0.0:
                self.cav[self.part_of[r]] = 1
                cnt += 1
        return cnt

    @ti.kernel
    def _scatter_pressure(self, dt_: ti.f64):
        """P_i from the solution; quasi-compressible: also P^(n+1) = (Q + kappa P^n)/(1 + kappa)."""
        dt = ti.cast(dt_, self.real)
        rho = self.const.rho
        ti.loop_config(serialize=self.serial)
        for i in range(self.n):
            r = self.row_of[i]
            if r >= 0:
                self.p[i] = self.pcg.x[r]
                if ti.math.isnan(self.p[i]) or ti.math.isinf(self.p[i]):
                    self._flag_nan(i, 2)
            else:
                self.p[i] = 0.0
                if ti.static(self.const.surface_lagged):
                    self.p[i] = self.p_surf[i]
            if ti.static(self.const.c_sound > 0.0):
                if ti.static(self.const.bulk_relax > 0.0):
                    gain, ref = self._bulk_terms(i, dt)
                    self.p_th[i] = self.p_th[i] + (self.p[i] - ref) / gain if r >= 0 else self.p[i]
                else:
                    kap = self._kappa(dt)
                    self.p_th[i] = (self.p[i] + kap * self.p_th[i]) / (1.0 + kap) if r >= 0 else self.p[i]
                if ti.static(not self.const.density_memory):
                    # P^(n+1) - P^n = -rho c^2 dt div u^(n+1): the row's density term, whose share of
                    # (Q - P^n)/(1 + kappa) is rho c^2 gamma (dt div u* + dn/n0), is not remembered
                    if r >= 0:
                        self.p_th[i] -= rho * self.const.c_sound * self.const.c_sound * self.p_dens[i]
                if ti.static(self.const.bulk_relax > 0.0):
                    self.p_visc[i] = self.p[i] - self.p_th[i]      # s^(n+1) = Q - P^(n+1)

    @ti.func
    def _bulk_terms(self, i, dt):
        """(g, Q_ref) of the quasi-compressible row (Q - Q_ref)/(g (c dt)^2), Q = Q_ref + g (P^(n+1) - P^n).

        At once (model.bulk_relaxation = 0): Q = P^(n+1) + kappa (P^(n+1) - P^n), so g = 1 + kappa and
        Q_ref = P^n. Relaxed over tau = m l/c: s^(n+1) = (s^n + (dt/tau) kappa dP)/(1 + dt/tau), dt/tau =
        1/(m kappa), i.e. s^(n+1) = b (s^n + dP/m) with b = m kappa/(1 + m kappa); so Q = P^n + b s^n + (1 + b/m) dP:
        g = 1 + kappa/(1 + m kappa), Q_ref = P^n + b s^n. A steady rate gives s = kappa dP (the viscosity); a
        one-step jump dP gives s = b dP/m <= dP/m."""
        kap = self._kappa(dt)
        gain = 1.0 + kap
        ref = self.p_th[i]
        if ti.static(self.const.bulk_relax > 0.0):
            mk = self.const.bulk_relax * kap
            gain = 1.0 + kap / (1.0 + mk)
            ref += mk / (1.0 + mk) * self.p_visc[i]
        return gain, ref

    @ti.func
    def _kappa(self, dt):
        """The bulk viscosity's share kappa = l/(c dt) of the quasi-compressible PPE."""
        return self.const.acoustic_len / (self.const.c_sound * dt)

    @ti.func
    def _grad_weight(self, r):
        """g(r) of the gradient C sum (P_j + P_i) r_ij g(r): W(r)/r^2 (eq. 4), or sqrt(re/r - 1)/r."""
        g = 0.0
        if ti.static(self.const.grad_sqrt):
            if r < self.const.re_grad:
                g = ti.sqrt(self.const.re_grad / r - 1.0) / r
        else:
            g = w_ti(r, self.const.re_n) / (r * r)
        return g

    @ti.func
    def _grad_p(self, i):
        """Pressure gradient at particle i. 'sum', eq. (4): D/n0 sum (P_j + P_i) r_ij W / r^2 (with
        model.gradient_self = s: C (sum P_j r_ij g + s P_i sum r_ij g), the particle's own pressure scaled);
        'min' (Koshizuka): D/n0 sum (P_j - Pmin_i) r_ij W / r^2, Pmin_i the least P over i and
        its neighbours. Negative pressures are clipped to 0; dummies take no part.
        'corrected': M_i^-1 sum (P_j - P_i) r_ij g(r), M_i = sum r_ij (x) r_ij g(r) over the neighbours
        that take part in the PPE (unknowns and P = 0 particles); the lattice constant instead where
        det(C M_i) < CORR_DET_MIN (too few neighbours to fix a gradient)."""
        g = ti.Vector.zero(self.real, self.dim)
        if ti.static(self.const.gradient_corrected):
            acc = self._corrected_sums(i)
            g = self._corrected_gradient(acc)
            if ti.static(self.const.corr_repel):
                # repulsion by the local excess P_i - Pmin_i >= 0 (Koshizuka's 'min' offset): it keeps
                # particles apart without a pre-stress that grows with the absolute pressure
                pmin = ti.min(self.p[i], self.nmin(i, self.const.re_grad, 1e30, self._pair_pmin))
                for a in ti.static(range(self.dim)):
                    g[a] += self.const.c_gradp * (self.p[i] - pmin) * acc[self.dim * (self.dim + 1) + a]
        else:
            g = self._lattice_gradient(i)
            if ti.static(self.const.surface_mirror):
                if self.surf[i]:
                    g = self._mirror_normal(i, g)
        return g

    @ti.func
    def _outward_normal(self, i):
        """(e, 1): e = F/|F| (eq. 8), a surface particle's outward normal; (F, 0) where F = 0."""
        f = self.nsum(i, self.const.re_n, ti.Vector.zero(self.real, self.dim), self._pair_f)
        nrm = f.norm()
        e = f
        has = 0
        if nrm > 0.0:
            e = f / nrm
            has = 1
        return e, has

    @ti.func
    def _mirror_normal(self, i, g):
        """Surface particle: g + (g.e) e, e = F/|F| its outward normal (eq. 8). Its neighbourhood is the
        half below the surface; neighbours mirrored across it would double the normal component."""
        e, has = self._outward_normal(i)
        res = g
        if has:
            res = g + g.dot(e) * e
        return res

    @ti.func
    def _corrected_sums(self, i):
        return self.nsum(i, self.const.re_grad, ti.Vector.zero(self.real, self.dim * (self.dim + 2)), self._pair_grad_corr)

    @ti.func
    def _corrected_gradient(self, acc):
        """M^-1 C sum (P_j - P_i) r_ij g(r), M = C sum r_ij (x) r_ij g(r); the lattice constant C alone
        where det(M) < CORR_DET_MIN (too few neighbours to fix a gradient)."""
        b = ti.Vector.zero(self.real, self.dim)
        mat = ti.Matrix.zero(self.real, self.dim, self.dim)
        for a in ti.static(range(self.dim)):
            b[a] = acc[a]
            for c in ti.static(range(self.dim)):
                mat[a, c] = self.const.c_gradp * acc[self.dim * (a + 1) + c]
        g = self.const.c_gradp * b
        if mat.determinant() > CORR_DET_MIN:
            g = mat.inverse() @ (self.const.c_gradp * b)
        return g

    @ti.func
    def _lattice_gradient(self, i):
        """<grad P>_i = C (sum_j P_j r_ij g(r) + s P_i sum_j r_ij g(r)) (eq. 4 with s = 1; s =
        model.gradient_self, 0.5 by default), or with gradient = 'min' the offset -Pmin_i in place of s P_i."""
        g = ti.Vector.zero(self.real, self.dim)
        pi = ti.max(self.p[i], 0.0)
        offset = self.const.grad_self * pi     # model.gradient_self: 1 = eq. 4, 0.5 by default
        if ti.static(self.const.gradient_min):
            offset = -ti.min(pi, self.nmin(i, self.const.re_grad, 1e30, self._pair_pmin))
        both = self.nsum(i, self.const.re_grad, ti.Vector.zero(self.real, 2 * self.dim), self._pair_grad_shape)
        for a in ti.static(range(self.dim)):
            g[a] = self.const.c_gradp * (both[a] + offset * both[self.dim + a])
        return g

    @ti.func
    def _pair_grad_corr(self, i, j, rij, r):
        """((P_j - P_i) r_ij g(r), r_ij (x) r_ij g(r)) over neighbours that take part in the PPE."""
        res = ti.Vector.zero(self.real, self.dim * (self.dim + 2))
        if self.kind[j] != DUMMY and (self.row_of[j] >= 0 or self.surf[j] == 1 or self.cav[j] == 1):
            gr = self._grad_weight(r)
            dp = self.p[j] - self.p[i]
            for a in ti.static(range(self.dim)):
                res[a] = dp * rij[a] * gr
                if ti.static(self.const.corr_repel):       # sum r_ij g(r): only the repulsion uses it
                    res[self.dim * (self.dim + 1) + a] = rij[a] * gr
                for c in ti.static(range(self.dim)):
                    res[self.dim * (a + 1) + c] = rij[a] * rij[c] * gr
        return res

    @ti.func
    def _pair_grad_shape(self, i, j, rij, r):
        """(P_j r_ij g(r), r_ij g(r)) in one pass; dummies take no part in either."""
        res = ti.Vector.zero(self.real, 2 * self.dim)
        if self.kind[j] != DUMMY:
            gr = self._grad_weight(r)
            pj = ti.max(self.p[j], 0.0)
            for a in ti.static(range(self.dim)):
                res[a] = pj * rij[a] * gr
                res[self.dim + a] = rij[a] * gr
        return res

    @ti.func
    def _pair_lap_p(self, i, j, rij, r):
        return (self.p[j] - self.p[i]) * w_ti(r, self.const.re_lap)

    @ti.kernel
    def _operators_of_p(self):
        """Test hook: Laplacian (eq. 5) of the p field into div, gradient (eq. 4) into dv; every active
        non-dummy particle takes part (as a PPE unknown would)."""
        for i in range(self.n):
            self.surf[i] = 0
            self.cav[i] = 0
            self.row_of[i] = 0 if self.active[i] and self.kind[i] != DUMMY else -1
        for i in range(self.n):
            if self.active[i] and self.kind[i] != DUMMY:
                self.div[i] = self.const.c_lap * self.nsum(i, self.const.re_lap, 0.0, self._pair_lap_p)
                self.dv[i] = self._grad_p(i)

    def operators_of(self, phi):
        """(Laplacian, gradient) of a particle field phi at the current positions (for tests)."""
        self.grid.build(self.x, self.active, self.kind)
        self.p.from_numpy(np.asarray(phi, dtype=self.np_real))
        self._operators_of_p()
        return self.div.to_numpy(), self.dv.to_numpy()

    @ti.kernel
    def _gradient_of_p(self):
        for i in range(self.n):
            if self.active[i] and self.kind[i] == FLUID:
                self.dv[i] = self._grad_p(i)

    def gradient_at_rest(self, phi):
        """The corrector's pressure gradient of a field phi with the free-surface flags of the current
        positions, nothing moved (tests)."""
        self.surface_at_rest()
        self.p.from_numpy(np.asarray(phi, dtype=self.np_real))
        self._gradient_of_p()
        return self.dv.to_numpy()

    def surface_at_rest(self):
        """Number density and free-surface flags at the current positions, nothing moved (tests)."""
        self.grid.build(self.x, self.active, self.kind)
        self.vstar.copy_from(self.v)
        self._density_surface()
        return self.nd.to_numpy(), self.surf.to_numpy().astype(bool)

    @ti.func
    def _pair_div_v(self, i, j, rij, r):
        """Divergence term of the velocity: (u_j - u_i).(r_j - r_i) W / r^2 (scaled by D/n0 outside)."""
        return (self.v[j] - self.v[i]).dot(rij) * w_ti(r, self.const.re_n) / (r * r)

    @ti.func
    def _pair_crowd(self, i, j, rij, r):
        return rij * w_ti(r, self.const.re_n) / (r * r)

    @ti.func
    def _collision_dv(self, j, rij, r, dvel):
        """The velocity change of i in its collision with j: a pair closer than col_dist whose relative
        velocity dvel = u_j - u_i brings it closer exchanges (1 + e) of that approach, split evenly between
        two fluid particles (all of it to i against a wall)."""
        dv = ti.Vector.zero(self.real, self.dim)
        if r < self.const.col_dist and r > 0:
            e = rij / r
            vr = dvel.dot(e)
            if vr < 0.0:
                share = 0.5
                if self.kind[j] != FLUID:
                    share = 1.0
                dv = share * (1.0 + self.const.restitution) * vr * e
        return dv

    @ti.func
    def _pair_collide(self, i, j, rij, r):
        return self._collision_dv(j, rij, r, self.v[j] - self.v[i])

    @ti.func
    def _pair_collide_star(self, i, j, rij, r):
        return self._collision_dv(j, rij, r, self.vstar[j] - self.vstar[i])

    @ti.kernel
    def _collide_predicted(self, dt_: ti.f64):
        """model.collision_stage = 'predictor': the pair collisions on u* at r*, before the PPE sees
        the approach (u* += du, r* += dt du)."""
        self._collisions(ti.cast(dt_, self.real), self.vstar, self._pair_collide_star)

    @ti.func
    def _collisions(self, dt, vel: ti.template(), pair: ti.template()):
        """Every fluid particle's collision velocity change from pair (on vel's velocities), then
        vel += du and x += dt du."""
        ti.loop_config(serialize=self.serial)
        for i in range(self.n):
            if self.active[i] and self.kind[i] == FLUID:
                self.dv[i] = self.nsum(i, self.const.col_dist, ti.Vector.zero(self.real, self.dim), pair)
        ti.loop_config(serialize=self.serial)
        for i in range(self.n):
            if self.active[i] and self.kind[i] == FLUID:
                vel[i] += self.dv[i]
                self.x[i] += dt * self.dv[i]

    @ti.kernel
    def _correct(self, dt_: ti.f64):
        """Corrector: u = u* - dt/rho <grad P> (eq. 4) and r = r* + dt (u - u*), fluid only."""
        dt = ti.cast(dt_, self.real)    # f64 arguments, computed in the case's precision
        ti.loop_config(serialize=self.serial)
        for i in range(self.n):
            if self.active[i] and self.kind[i] == FLUID:
                self.dv[i] = -dt / self.const.rho * self._grad_p(i)
        ti.loop_config(serialize=self.serial)
        for i in range(self.n):
            if self.active[i] and self.kind[i] == FLUID:
                self.v[i] = self.vstar[i] + self.dv[i]
                self.x[i] += dt * self.dv[i]

    @ti.kernel
    def _collide_and_shift(self, dt_: ti.f64):
        """Pair collisions (pairs closer than collision_distance that approach exchange momentum with
        the restitution), particle shifting, and the divergence the step leaves (each if selected)."""
        dt = ti.cast(dt_, self.real)
        if ti.static(self.const.collision and not self.const.collide_early):
            self._collisions(dt, self.v, self._pair_collide)
        if ti.static(self.const.shifting > 0.0):
            # particle shifting: dr_i = -beta l0^2 (D/n0) sum_j r_ij W / r^2 (away from crowding);
            # surface particles move only along the surface (component along F removed)
            ti.loop_config(serialize=self.serial)
            for i in range(self.n):
                if self.active[i] and self.kind[i] == FLUID:
                    sh = self.nsum(i, self.const.re_n, ti.Vector.zero(self.real, self.dim), self._pair_crowd)
                    d = -self.const.shifting * self.l0 * self.l0 * self.const.c_grad * sh
                    if self.surf[i]:
                        e, has = self._outward_normal(i)
                        if has:
                            d -= d.dot(e) * e
                    self.dv[i] = d
            ti.loop_config(serialize=self.serial)
            for i in range(self.n):
                if self.active[i] and self.kind[i] == FLUID:
                    self.x[i] += self.dv[i]
        if ti.static(self.const.div_relax < 1.0):
            # the divergence the step leaves, at the corrected positions: the next PPE takes the fraction
            # beta of it, and all of what changes after (the predictor, particles closing in)
            ti.loop_config(serialize=self.serial)
            for i in range(self.n):
                self.div_left[i] = 0.0
                if self.active[i] and self.grid.wet[i]:
                    self.div_left[i] = self.const.c_grad * self.nsum(i, self.const.re_n, 0.0, self._pair_div_v)

    @ti.kernel
    def _seal_slot(self):
        """dam.seal: the plate slides through a sealed slot in the floor (its part below the floor is at
        rest, set in _predict, as the floor it stands in for). A fluid particle below the
        floor's surface (y < 0) with x in [dam.x - l0, x_face + l0] (the plate's span and the seams at
        its faces) is put back at its mirror image, y -> -y, and its downward velocity is removed,
        u_y -> max(u_y, 0): water that follows the sinking plate stops at the floor."""
        ti.loop_config(serialize=self.serial)
        for i in range(self.n):
            if self.active[i] and self.kind[i] == FLUID:
                xi = self.x[i]
                if xi[1] < 0.0 and xi[0] >= self.const.slot_lo and xi[0] <= self.const.slot_hi:
                    self.x[i][1] = -xi[1]
                    self.v[i][1] = ti.max(self.v[i][1], 0.0)

    @ti.kernel
    def _check_and_measure(self, x_face_: ti.f64):
        """NaN/Inf and escape checks, then the step's measures: the largest speed and |p|, the
        surface and fluid counts, the mean n*, and at a dam the volume downstream and the flux."""
        x_face = ti.cast(x_face_, self.real)
        for k in ti.static([S_UMAX, S_NSURF, S_NFLUID, S_NDOWN, S_FLUX, S_PMAX, S_NDSUM]):
            self.stats[k] = 0.0
        ti.loop_config(serialize=self.serial)
        for i in range(self.n):
            if self.active[i] and self.kind[i] == FLUID:
                xi = self.x[i]
                bad = not (all(ti.math.isnan(xi) == 0) and all(ti.math.isnan(self.v[i]) == 0) and
                           all(ti.math.isinf(xi) == 0) and all(ti.math.isinf(self.v[i]) == 0))
                if bad:
                    self._flag_nan(i, 3)
                    self.active[i] = 0
                elif any(xi < self.box_lo_v) or any(xi > self.box_hi_v):
                    self.active[i] = 0
                    self.stats[S_ESCAPED] += 1.0
                else:
                    ti.atomic_max(self.stats[S_UMAX], self.v[i].norm())
                    ti.atomic_max(self.stats[S_PMAX], ti.abs(self.p[i]))
                    self.stats[S_NDSUM] += self.nd[i]
                    self.stats[S_NFLUID] += 1.0
                    self.stats[S_NSURF] += ti.cast(self.surf[i], self.real)
                    if ti.static(self.const.has_dam):
                        if xi[0] > x_face:
                            self.stats[S_NDOWN] += 1.0
                        if ti.abs(xi[0] - x_face) < 0.5 * self.const.band:
                            self.stats[S_FLUX] += self.v[i][0]
        # largest displacement since the neighbour list was built, and the active count
        self.stats[S_DISP] = 0.0
        self.stats[S_NACTIVE] = 0.0
        ti.loop_config(serialize=self.serial)
        for i in range(self.n):
            if self.active[i]:
                ti.atomic_max(self.stats[S_DISP], (self.x[i] - self.grid.x_ref[i]).norm())
                self.stats[S_NACTIVE] += 1.0

    @ti.func
    def _cells_reduce(self, q, c_lo, c_hi, acc0, add: ti.template()):
        """acc = add(acc, i, q) over the active non-dummy particles binned in the grid cells c_lo..c_hi."""
        acc = acc0
        span = c_hi - c_lo + 1
        total = 1
        for a in ti.static(range(self.dim)):
            total *= span[a]
        for k in range(total):            # a loop over the box's cells, not unrolled: compiles fast
            rem = k
            cc = c_lo
            for b in ti.static(range(self.dim)):      # the last axis fastest, as ti.ndrange
                a = self.dim - 1 - b
                cc[a] = c_lo[a] + rem % span[a]
                rem = rem // span[a]
            c = self.grid.cell_index(cc)
            for m in range(self.grid.cell_start[c], self.grid.cell_start[c + 1]):
                i = self.grid.sorted[m]
                if self.active[i] and self.kind[i] != DUMMY:
                    acc = add(acc, i, q)
        return acc

    @ti.func
    def _add_sphere(self, acc, i, q):
        """(sum w, sum w P, least distance of a fluid particle off the free surface) within re_n of probe q,
        w = W(|x_i - x_q|). The arrival takes a body of water: spray and the film ahead of it are surface
        particles."""
        res = acc
        d = (self.x[i] - self.probe_x[q]).norm()
        if self.kind[i] == FLUID and self.surf[i] == 0:
            res[2] = ti.min(res[2], d)
        if d < self.const.re_n:
            w = w_ti(d, self.const.re_n)
            res[0] += w
            res[1] += w * self.p[i]
        return res

    @ti.func
    def _add_face(self, acc, i, q):
        """(sum w, sum w P) over the face of sensor q: within re_n of its plane, at most s/2 along it from
        its centre; w = W(distance from the plane)."""
        res = acc
        ax = self.probe_axis[q]
        d = self.x[i] - self.probe_x[q]
        dn = ti.abs(self.x[i][ax] - self.probe_plane[q])
        d[ax] = 0.0
        if dn < self.const.re_n and d.norm() <= self.probe_half[q]:
            w = w_ti(dn, self.const.re_n)
            res[0] += w
            res[1] += w * self.p[i]
        return res

    @ti.kernel
    def _probes(self):
        """Probe pressure = kernel-weighted mean of fluid and wall pressures within re_n;
        the nearest-fluid distance = distance to the nearest fluid particle off the free surface (arrival), searched in the probe's and
        the adjacent grid cells (1e30 when none is there: nearer than a cell size, >= re + skin)."""
        ti.loop_config(serialize=True)
        for q in range(self.probe_x.shape[0]):
            ci = self.grid.cell_coord(self.probe_x[q])
            c_lo = ti.max(ci - 1, 0)
            c_hi = ti.min(ci + 1, self.grid.dims_v - 1)
            acc = self._cells_reduce(q, c_lo, c_hi, ti.Vector([0.0, 0.0, 1e30], dt=self.real), self._add_sphere)
            pq = 0.0
            if acc[0] > 0:
                pq = acc[1] / acc[0]
            self.stats[N_STATS + q] = pq
            self.stats[N_STATS + self.n_pr + q] = acc[2]

    @ti.kernel
    def _sensors(self):
        """Sensor probes (probes.size = s > 0): the mean pressure over the wall face the sensor covers, a
        segment (2D) or a disc (3D) of diameter s on the face: sum w P / sum w over fluid and wall
        particles within re_n of the face's plane whose offset along the face from the sensor's centre
        is at most s/2, w = W(distance from the plane, re_n). Overwrites the kernel mean of _probes."""
        ti.loop_config(serialize=True)
        for q in range(self.probe_x.shape[0]):
            half = self.probe_half[q]
            if half > 0:
                # the face's box of cells; particles may have moved up to half the skin from their cell
                ext = ti.Vector.zero(self.real, self.dim) + (half + self.const.re_n + self.l0)
                ext[self.probe_axis[q]] = self.const.re_n + self.l0
                c_lo = self.grid.cell_coord(self.probe_x[q] - ext)
                c_hi = self.grid.cell_coord(self.probe_x[q] + ext)
                acc = self._cells_reduce(q, c_lo, c_hi, ti.Vector([0.0, 0.0], dt=self.real), self._add_face)
                pq = 0.0
                if acc[0] > 0:
                    pq = acc[1] / acc[0]
                self.stats[N_STATS + q] = pq

    # ================================================================== the step
    # ---- the stages of a step, in order (TIMED_STAGES); each is a public entry of its own
    def neighbours(self, dt):
        """Binning and the neighbour list, rebuilt unless no particle can have crossed the skin."""
        if self.reorder_every and self.steps % self.reorder_every == 0:
            self.sort_rows()
        if not self._list_still_valid(dt):
            self.grid.build(self.x, self.active, self.kind)
            self.n_built = int(self.grid.n_active[None])
        self.list_valid = True

    def predictor(self, dt, t_new):
        """u* = u + dt (nu lap u + g), r* = r + dt u* (eq. 5 for lap u), and the dam's motion to t_new (eq. 9)."""
        drop = speed = 0.0
        if self.const.has_dam:
            drop, speed = self.dam.drop(t_new), self.dam.speed(t_new)
        self._predict(dt, drop, speed)
        if self.const.collide_early:
            self._collide_predicted(dt)

    def density_surface(self):
        """n*, div u* and the free-surface flags at r* (eq. 8)."""
        self._density_surface()

    def assemble(self, dt):
        """The PPE rows (eq. 7, with the quasi-compressible term when selected)."""
        self._assemble(dt)

    def solve_pressure(self, dt):
        """PCG solve of the PPE; with negative_pressure = 'zero' the tension is set to P = 0 and the PPE
        solved again. Returns (CG iterations, residual, converged)."""
        iters, res, conv = self.pcg.solve()
        if self.const.zero_negative and self._mark_tension() > 0:
            # the sign-flipped PPE is an M-matrix: with the tension set to P = 0 the other unknowns
            # can only rise, so one re-solve leaves no P < 0 (up to the CG tolerance)
            self._assemble(dt)
            it2, res, conv = self.pcg.solve(slot=1)     # re-solves take fewer iterations: their own count
            iters += it2
        self._scatter_pressure(dt)
        return iters, res, conv

    def corrector(self, dt):
        """u = u* - dt/rho grad P (eq. 4), then the collisions and shifting selected, the dam's sealed
        slot (dam.seal), then the checks and the step's measures."""
        self._correct(dt)
        if (self.const.collision and not self.const.collide_early) or self.const.shifting > 0.0 \
                or self.const.div_relax < 1.0:
            self._collide_and_shift(dt)
        if self.const.dam_seal:
            self._seal_slot()
        self._check_and_measure(self.const.x_face)

    def probes(self):
        """Probe (and sensor) pressures and the nearest fluid particle to each probe."""
        if self.const.has_probes:
            self._probes()
            if self.has_sensors:
                self._sensors()

    def step(self, profile: bool = False):
        """Advance one time step; returns the step's measures (dict)."""
        dt = self.dt
        t_new = self.t + dt
        clock = _Clock(profile, self.stage_times)
        self.neighbours(dt)
        clock.lap("neighbours")
        self.predictor(dt, t_new)
        clock.lap("predictor")
        self.density_surface()
        clock.lap("density_surface")
        self.assemble(dt)
        clock.lap("ppe_assemble")
        iters, res, conv = self.solve_pressure(dt)
        clock.lap("ppe_solve")
        self.corrector(dt)
        clock.lap("corrector")
        if self.const.has_probes:
            self.probes()
            clock.lap("probes")
        s = self.stats.to_numpy()
        self.last_stats = s
        self.t = t_new
        self.steps += 1
        out = dict(t=self.t, dt=dt, courant=float(s[S_UMAX]) * dt / self.l0, cg_iters=iters,
                   cg_residual=res, cg_converged=conv, n_surface=int(s[S_NSURF]),
                   n_fluid_active=int(s[S_NFLUID]), n_escaped=int(s[S_ESCAPED]),
                   umax=float(s[S_UMAX]), n_unknowns=int(s[S_NROWS]), p_abs_max=float(s[S_PMAX]),
                   nd_mean=float(s[S_NDSUM]) / max(1.0, float(s[S_NFLUID])) / self.const.n0)
        if self.const.has_dam:
            out["n_down"] = int(s[S_NDOWN])
            out["flux"] = float(s[S_FLUX]) * self.l0 ** self.dim / self.const.band
        if self.const.has_probes:
            k = len(self.case.probes)
            out["probe_p"] = s[N_STATS:N_STATS + k].copy()
            out["probe_dmin"] = s[N_STATS + self.n_pr:N_STATS + self.n_pr + k].copy()
        if int(s[S_NAN_STAGE]) != 0:
            raise SimulationError(f"NaN or Inf at step {self.steps} (t = {self.t:.6g} s), stage "
                                  f"{NAN_STAGES[int(s[S_NAN_STAGE])]}, particle {int(s[S_NAN_IDX])}")
        if self.grid.overflow[None] > 0:
            raise SimulationError(
                f"neighbour capacity exceeded at step {self.steps}: {self.grid.overflow[None]} particles have "
                f"more than {self.grid.capacity} neighbours (max {self.grid.max_count[None]}); "
                f"raise solver.max_neighbours")
        self.last = out
        return out

    def _list_still_valid(self, dt):
        """The neighbour list holds every pair within re through this step if no particle has moved
        half the skin since it was built, counting this step's motion (bounded by
        1.5 dt (u_max + g dt), the dam's speed included), and no particle has left since."""
        if not self.list_valid:
            return False
        s = self.last_stats
        speed = s[S_UMAX] + self.const.gravity * dt
        if self.const.has_dam:
            speed = max(speed, self.dam.speed(self.t + dt), self.dam.speed(self.t))
        move = 1.5 * dt * speed
        return s[S_DISP] + move < self.half_skin and int(s[S_NACTIVE]) == self.n_built

    def neighbour_state(self):
        """What a checkpoint needs to rebuild the very list the run is using (see restore_neighbours)."""
        return dict(x_ref=self.grid.x_ref.to_numpy(), n_active_built=np.array(self.n_built),
                    list_valid=np.array(int(self.list_valid)))

    def restore_neighbours(self, x_ref, n_active_built, list_valid, stats):
        """Rebuild the list at the positions it was built at, so a resumed run reuses the same list
        (and makes the same rebuild decisions) as the uninterrupted run."""
        self.dv.from_numpy(np.asarray(x_ref, dtype=self.np_real))
        self.grid.build(self.dv, self.active, self.kind)
        self.n_built = int(n_active_built)
        self.list_valid = bool(int(list_valid))
        self.last_stats = np.asarray(stats)

    def adapt_dt(self, o):
        """After a step (its measures o): with time.adaptive, dt = min(time.dt, courant_target l0 / u_max,
        0.5 l0^2 / (2 D nu), 0.25 sqrt(l0 / g)), stopping below dt_min or when a step's Courant number
        passes courant_stop x courant_target; otherwise stop when the Courant number passes courant_max."""
        tm = self.case.time
        n_fl = self.n_fluid
        if self.nd_mean0 is None:
            self.nd_mean0 = o["nd_mean"]
        change = self.nd_mean0 / o["nd_mean"] - 1.0 if o["nd_mean"] > 0 else math.inf
        if abs(change) > self.case.domain.max_volume_change:
            raise SimulationError(
                f"the fluid's volume (from its mean number density) has changed by {100 * change:+.0f} % since the "
                f"first step, at t = {o['t']:.5f} s (step {self.steps}), more than domain.max_volume_change = "
                f"{self.case.domain.max_volume_change}: the flow is not resolved; lower time.dt / "
                f"time.courant_target or model.gamma")
        if o["n_escaped"] > self.case.domain.max_escaped_fraction * n_fl:
            raise SimulationError(
                f"{o['n_escaped']} of {n_fl} fluid particles ({100 * o['n_escaped'] / n_fl:.0f} %) have left the "
                f"domain by t = {o['t']:.5f} s (step {self.steps}), more than domain.max_escaped_fraction = "
                f"{self.case.domain.max_escaped_fraction}: the flow is blown apart (largest |p| "
                f"{o['p_abs_max']:.3g} Pa); lower time.dt / time.courant_target or model.gamma")
        if tm.adaptive:
            dt_new = min(tm.dt, tm.courant_target * self.l0 / max(o["umax"], 1e-30), self.const.dt_viscous, self.const.dt_body)
            if dt_new < tm.dt_min:
                self._pressure_runaway(o)
                raise SimulationError(
                    f"adaptive dt would fall to {dt_new:.3g} s, below time.dt_min = {tm.dt_min} at "
                    f"t = {o['t']:.5f} s (step {self.steps}, u_max = {o['umax']:.3g} m/s): the flow is blowing up; "
                    f"lower time.dt (the cap of the adaptive dt) or time.courant_target")
            # the dt follows the previous step's u_max, so a step's Courant number stays near the
            # target (measured: up to 1.9 x in the committed runs, 2.2 x in the stability study's Courant
            # rows, docs/studies.md); far past it (8.8-50 x, measured) the flow has outrun the dt within a step
            # and can reach NaN before dt falls below dt_min
            if o["courant"] > tm.courant_stop * tm.courant_target:
                self._pressure_runaway(o)
                raise SimulationError(
                    f"Courant number {o['courant']:.3g} at t = {o['t']:.5f} s (step {self.steps}, u_max = "
                    f"{o['umax']:.3g} m/s) is more than time.courant_stop = {tm.courant_stop:g} times "
                    f"time.courant_target = {tm.courant_target:g}: the flow outran the adaptive dt and is blowing "
                    f"up; lower time.dt (the cap of the adaptive dt) or time.courant_target")
            self.dt = dt_new
        elif o["courant"] > tm.courant_max:
            self._pressure_runaway(o)
            raise SimulationError(
                f"Courant number {o['courant']:.3f} exceeds time.courant_max = {tm.courant_max} "
                f"at t = {o['t']:.5f} s (step {self.steps}); reduce time.dt or set time.adaptive = true")

    def _pressure_runaway(self, o):
        """Before a speed guard stops the run: if the largest |p| is past PRESSURE_CAUSE x rho g H, the
        speeds come from the pressure, not from too long a time step, and the message says so."""
        scale = self.case.rho_g_h
        if scale <= 0 or o["p_abs_max"] <= PRESSURE_CAUSE * scale:
            return
        p = np.abs(self.p.to_numpy())
        p[~self.active.to_numpy().astype(bool)] = 0.0
        i = int(np.argmax(p))
        where = ", ".join(f"{c:.4g}" for c in self.x.to_numpy()[i])
        kind = {FLUID: "fluid", WALL: "wall", DUMMY: "dummy"}[int(self.parts.kind[i])]
        raise SimulationError(
            f"the pressure ran away at t = {o['t']:.5f} s (step {self.steps}): largest |p| = {p[i]:.4g} Pa = "
            f"{p[i] / scale:.3g} rho g H (H = {scale / (self.const.rho * self.const.gravity):.4g} m) at ({where}) m, {kind} "
            f"particle {i}; the largest speed ({o['umax']:.3g} m/s, Courant number {o['courant']:.3g}) follows "
            f"from it. A smaller dt will not help: the pressure model is unstable here (see the model options "
            f"model.divergence_relaxation and model.negative_pressure)")

    def sort_rows(self):
        """Number the PPE rows lexicographically: by height y, then (3D) z, then x."""
        x = self.x.to_numpy()
        keys = [x[:, a] for a in range(self.dim) if a != 1] + [x[:, 1]]     # the last key sorts first
        self.order.from_numpy(np.lexsort(keys).astype(np.int32))

    # ================================================================== host views
    def snapshot(self):
        return dict(t=self.t, x=self.x.to_numpy(), v=self.v.to_numpy(), p=self.p.to_numpy(),
                    kind=self.kind.to_numpy(), active=self.active.to_numpy().astype(bool),
                    is_dam=self.parts.is_dam.copy(), nd=self.nd.to_numpy(), surf=self.surf.to_numpy())

    def counts(self):
        k = self.parts.kind
        return dict(n_total=int(self.n), n_fluid=int((k == FLUID).sum()), n_wall=int((k == WALL).sum()),
                    n_dummy=int((k == DUMMY).sum()), n_dam=int(self.parts.is_dam.sum()))


class _Clock:
    def __init__(self, on, acc):
        self.on, self.acc = on, acc
        if on:
            ti.sync()
            self.t0 = time.perf_counter()

    def lap(self, name):
        if self.on:
            ti.sync()
            t = time.perf_counter()
            self.acc[name] = self.acc.get(name, 0.0) + (t - self.t0)
            self.t0 = t

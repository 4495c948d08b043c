"""Case files: strict, typed TOML read into frozen dataclasses.

Every table and key is declared here with its type, default and allowed range. An unknown
key, a wrong type or a value out of range raises :class:`CaseError` naming the key, the value
and what was expected; the command line turns it into exit code 2 before any work is done.
"""
from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, field, fields
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


F32_MIN_TOL = 1e-6      # the smallest CG tolerance f32 reaches (a relative residual; the solver refuses less)


class CaseError(ValueError):
    """A case file (or an override) that cannot be run."""


# --------------------------------------------------------------------------- schema helpers
def _opt(default, *, lo=None, hi=None, lo_open=False, hi_open=False, choices=None, doc=""):
    """A dataclass field with validation metadata."""
    meta = dict(lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, choices=choices, doc=doc)
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: type(default)(default), metadata=meta)
    return field(default=default, metadata=meta)


REQUIRED = object()

# The 'sqrt' gradient's radius per dimension [l0] where model.re_grad = 0: the loaded square lattice is
# stable at 2.3 and the cubic one at 2.48, where 2.3 has a growing shear mode (docs/pressure.md, 3D).
RE_GRAD_STABLE = {2: 2.3, 3: 2.48}


@dataclass(frozen=True)
class Domain:
    dim: int = _opt(2, choices=(2, 3), doc="space dimension D")
    l0: float = _opt(0.002, lo=0.0, lo_open=True, doc="initial particle spacing [m]")
    tank_length: float = _opt(0.4, lo=0.0, lo_open=True, doc="inner length along x [m]")
    tank_height: float = _opt(0.4, lo=0.0, lo_open=True, doc="wall height along y [m]")
    tank_width: float = _opt(0.1, lo=0.0, lo_open=True, doc="inner width along z, 3D only [m]")
    wall_layers: int = _opt(2, lo=1, hi=4, doc="WALL layers (pressure solved) facing the fluid")
    dummy_layers: int = _opt(2, lo=0, hi=6, doc="DUMMY layers behind the walls")
    escape_margin: float = _opt(5.0, lo=0.0, lo_open=True,
                                doc="particles farther than this many l0 outside the tank's walls or below its "
                                    "floor are deactivated")
    max_particles: int = _opt(50_000_000, lo=1, doc="refuse tanks whose box holds more l0 lattice sites than this "
                                                    "(a guard against a mistyped l0)")
    ceiling: float = _opt(3.0, lo=1.0, doc="the open top: particles above ceiling * tank_height are deactivated "
                                            "(below it, splashes above the walls fall back in)")
    max_escaped_fraction: float = _opt(0.25, lo=0.0, hi=1.0, lo_open=True,
                                       doc="stop the run once more than this fraction of the fluid particles "
                                           "has left the domain (a flow blown apart is not a result)")
    max_volume_change: float = _opt(0.5, lo=0.0, lo_open=True,
                                    doc="stop the run once the fluid's volume, estimated from its mean number "
                                        "density, has changed by more than this fraction since the first step")


@dataclass(frozen=True)
class Fluid:
    rho: float = _opt(1000.0, lo=0.0, lo_open=True, doc="density [kg/m^3]")
    nu: float = _opt(1e-6, lo=0.0, doc="kinematic viscosity [m^2/s]")
    gravity: float = _opt(9.81, lo=0.0, doc="gravity, acting along -y [m/s^2]")


@dataclass(frozen=True)
class Water:
    min: list = _opt([0.0, 0.0], doc="lower corner of the water block [m]")
    max: list = _opt([0.1, 0.2], doc="upper corner of the water block [m]")
    jitter: float = _opt(0.0, lo=0.0, hi=0.1, doc="moves each initial fluid position by a uniform random offset in "
                                                  "[-jitter, jitter] l0 on every axis (0 = the exact lattice); "
                                                  "for ensembles that sample round-off")
    seed: int = _opt(0, lo=0, doc="seed of the jitter's random numbers (with the block's index)")


@dataclass(frozen=True)
class Dam:
    x: float = _opt(0.1, lo=0.0, lo_open=True, doc="upstream face of the dam plate [m]")
    thickness_layers: int = _opt(4, lo=2, hi=16, doc="plate thickness in particle layers (delta = n l0)")
    height: float = _opt(0.2, lo=0.0, lo_open=True, doc="dam height H_d [m]")
    T: float = _opt(0.2, lo=0.0, doc="withdrawal time [s]; 0 removes the dam at t = 0")
    zdd: float = _opt(-1.0, doc="crest drop ZDD over T [m]; negative means = height")
    seal: bool = _opt(True, doc="the plate slides through a sealed slot in the floor: its part below the floor "
                                 "stands in for the floor at rest (zero velocity), and a fluid particle found below "
                                 "the floor's surface (y < 0) within l0 of the plate's faces is put back at its "
                                 "mirror image above the floor, its downward velocity removed; off, water can run "
                                 "down the seams between the floor's edge and the sinking plate and leave the tank")


@dataclass(frozen=True)
class Time:
    dt: float = _opt(1e-4, lo=0.0, lo_open=True, doc="time step [s]")
    end_time: float = _opt(1.0, lo=0.0, lo_open=True, doc="simulated time [s]")
    courant_max: float = _opt(0.2, lo=0.0, lo_open=True, hi=1.0, doc="largest Courant number u_max dt / l0")
    adaptive: bool = _opt(False, doc="set dt each step to the least of time.dt, courant_target * l0 / u_max, "
                                     "0.5 l0^2 / (2 D nu) (viscosity) and 0.25 sqrt(l0 / g) (body force), "
                                     "stopping below dt_min, instead of stopping when courant_max is exceeded")
    courant_target: float = _opt(0.1, lo=0.0, lo_open=True, hi=1.0,
                                 doc="Courant number the adaptive dt aims at")
    dt_min: float = _opt(1e-6, lo=0.0, lo_open=True, doc="smallest dt when adaptive; below it the run stops [s]")
    stop_after_arrival: float = _opt(0.0, lo=0.0, doc="> 0: end the run this long after the water reaches the "
                                                       "first probe (a fluid particle off the free surface within 2 l0) [s]; 0 = off")
    courant_stop: float = _opt(5.0, lo=1.0, lo_open=True,
                               doc="an adaptive run stops when a step's Courant number passes this many times "
                                   "courant_target: the flow outran the dt (blowing up)")


@dataclass(frozen=True)
class Model:
    re_n: float = _opt(2.1, lo=1.0, hi=4.0, doc="radius of number density, gradient, divergence, F [l0]")
    re_lap: float = _opt(2.1, lo=1.0, hi=4.0, doc="radius of the Laplacian (viscosity, PPE) [l0]")
    gamma: float = _opt(0.001, lo=0.0, hi=1.0, doc="mixed-source weight of the density term (eq. 7)")
    wall_gamma: float = _opt(0.0, lo=-1.0, hi=1.0,
                             doc="gamma of wall-particle rows (negative = same as gamma); 0 drops the "
                                 "density term there, since walls cannot compress")
    density_source: str = _opt("interior", choices=("full", "compression", "interior"),
                               doc="density term of eq. 7: 'full' uses n* - n0, 'compression' only "
                                   "max(n* - n0, 0) (a deficit near a free surface is no expansion), "
                                   "'interior' n* - n0 where no neighbour within re_n is on the surface, "
                                   "max(n* - n0, 0) next to it")
    wall_unknowns: str = _opt("fluid", choices=("fluid", "bulk"),
                              doc="which wall particles get a pressure unknown (if not on the surface): "
                                  "'fluid' = a fluid neighbour within max(re_n, re_lap) (the paper's); 'bulk' = a "
                                  "fluid neighbour there that is not on the free surface, so spray or a "
                                  "film of surface particles alone leaves the wall at P = 0")
    wall_pressure: str = _opt("divergence", choices=("divergence", "neumann"),
                              doc="the wall particles' rows: 'divergence' = eq. 7 as for fluid (the source of their "
                                  "own div u*, the quasi-compressible memory); 'neumann' = the wall's pressure is "
                                  "the water's, carried through the wall as at rest under gravity: "
                                  "sum w_ij (P_i - P_j) = rho sum w_ij g.(r_i - r_j) over the row's neighbours, "
                                  "the discrete dP/dn = rho g.n of a wall at rest, so a wall row reads no "
                                  "divergence of its own and the fluid rows alone stop the water")
    free_surface: str = _opt("flag", choices=("flag", "spp"),
                             doc="free-surface condition: 'flag' = particles flagged as surface are P = 0 (Dirichlet); "
                                 "'spp' = every fluid particle is solved for, and one with n* < n0 gets a space "
                                 "potential particle at P = 0 of weight n0 - n* on its diagonal (the flags then "
                                 "serve only the arrival and the wall rules)")
    spp_weight: float = _opt(1.0, lo=0.0, lo_open=True, hi=4.0,
                             doc="free_surface = 'spp': the space potential particle's weight in units of n0 - n*; "
                                 "2 puts the zero of a linear pressure half a spacing above a full top row")
    surface_n_low: float = _opt(0.8, lo=0.0, hi=1.0, doc="surface if n* < this * n0")
    surface_n_high: float = _opt(0.97, lo=0.0, hi=1.0, doc="surface if n* < this * n0 and |F| > alpha")
    surface_count: float = _opt(0.0, lo=0.0, hi=1.0,
                                doc="surface also if a particle has fewer neighbours within re_n than this "
                                    "fraction of a full lattice's (0 = off); a close pair alone can lift n* "
                                    "above 0.8 n0")
    surface_alpha: float = _opt(0.5, lo=0.0, doc="threshold alpha on |F| (eq. 8)")
    surface_interior_min: int = _opt(0, lo=0, hi=64,
                                     doc="surface also if a fluid particle has fewer interior (unflagged) fluid "
                                         "neighbours within re_n than this, after the other rules (0 = off): a "
                                         "film or clump too thin to hold a pressure of its own")
    divergence_relaxation: float = _opt(1.0, lo=0.0, hi=1.0,
                                        doc="beta: the PPE's velocity source is div u* - (1 - beta) e, e the divergence "
                                            "of the corrected velocity at the corrected positions of the last step: a "
                                            "step removes the fraction beta of what the last one left and all that "
                                            "arises since; 1 = eq. 7 as written (div u*)")
    entry_relaxation: float = _opt(0.1, lo=0.0, hi=1.0, lo_open=True,
                                   doc="beta_e: a fluid particle that leaves the free surface (P = 0 the step "
                                       "before, a pressure unknown now) removes only the fraction beta_e of the "
                                       "divergence it carries in, which no equation held while it was a "
                                       "Dirichlet particle, and the fraction beta_e of what is left in each step "
                                       "after; all divergence arising since is removed at once (1 = off). It acts "
                                       "with free_surface = 'flag' only: with 'spp' every fluid particle is an "
                                       "unknown, so none enters the unknowns")
    wall_divergence: str = _opt("normal", choices=("full", "normal", "fluid", "slip"),
                                doc="the wall neighbours' share of div u* (eq. 4): 'full' = (u*_j - u*_i).r_ij W / r^2 "
                                    "as for fluid pairs; 'normal' = only the relative velocity's component along the "
                                    "wall particle's inward normal n_j, ((u*_j - u*_i).n_j)(n_j.r_ij) W / r^2, so water "
                                    "sliding along a wall does not read the wall lattice's spacing as compression; "
                                    "'fluid' = 'normal' in the fluid particles' rows, 'full' in the wall particles' own; "
                                    "'slip' = 'normal' in the fluid rows, and in a wall particle's row the full relative "
                                    "velocity less the water's slip there (its fluid neighbours' mean velocity along the "
                                    "wall), so the water's stretching along the wall counts but its sliding does not")
    negative_pressure: str = _opt("zero", choices=("clip", "zero"),
                                  doc="'clip': negative pressures of the PPE solution are clipped to 0 in the "
                                      "gradient (the paper's); 'zero': unknowns whose solved P < 0 are set to P = 0 "
                                      "(Dirichlet) and the PPE re-solved, so the gradient uses the PPE's solution")
    sound_speed_factor: float = _opt(10.0, lo=0.0,
                                     doc="quasi-compressibility: the PPE becomes -lap P + (P - P^n)/(c dt)^2 = the "
                                         "source, with c = this x sqrt(2 g H), H the highest water surface at t = 0; "
                                         "0 = incompressible (eq. 7 as written)")
    acoustic_damping: float = _opt(0.3, lo=0.0,
                                   doc="quasi-compressibility's bulk viscosity zeta = rho c l, l = this x H: the "
                                       "corrector's pressure is P + zeta (P - P^n)/(rho c^2 dt), which damps the "
                                       "sound waves of the reservoir (0 = none)")
    bulk_relaxation: float = _opt(0.0, lo=0.0, hi=100.0,
                                  doc="quasi-compressibility: the bulk viscous stress s = Q - P relaxes towards "
                                      "zeta (-div u) over tau = this x l/c instead of taking it at once (a Maxwell "
                                      "element: a viscosity for slow changes, a stiffness of at most the step's own "
                                      "P^(n+1) - P^n / this for a one-step jump); 0 = at once (s = kappa (P^(n+1) - P^n))")
    density_memory: bool = _opt(True,
                                doc="quasi-compressibility: whether the equation-of-state pressure P^n keeps the density "
                                    "term's share of each step's solution (true: P^(n+1) = (Q + kappa P^n)/(1 + kappa), "
                                    "so the density error is integrated into P like an integral controller); false: "
                                    "P^(n+1) = P^n - rho c^2 dt div u^(n+1), and the density term corrects only the "
                                    "step it is solved in")
    gradient: str = _opt("sum", choices=("sum", "min", "corrected", "corrected_min"),
                         doc="pressure gradient: 'sum' = paper eq. 4 (P_j + P_i); 'min' = Koshizuka (P_j - Pmin_i); "
                             "'corrected' = (P_j - P_i) with each particle's correction matrix, exact for a linear "
                             "field in any arrangement")
    gradient_weight: str = _opt("sqrt", choices=("paper", "sqrt"),
                                doc="pair weight g(r) of the gradient C sum (P_j + P_i) r_ij g(r): 'paper' = "
                                    "W(r)/r^2 within re_n (eq. 4, C = D/n0); 'sqrt' = sqrt(re_grad/r - 1)/r within "
                                    "re_grad, C from the lattice (linear fields exact), stable on a loaded lattice")
    gradient_self: float = _opt(0.5, lo=-1.0, hi=1.0,
                                doc="'sum' gradient as C (sum P_j r_ij g(r) + s P_i sum r_ij g(r)), s this: 1 = eq. 4 "
                                    "(P_j + P_i); 0 = the neighbours' pressures alone; -1 = the difference form "
                                    "(P_j - P_i). The own term acts where sum r_ij g(r) != 0: at and under the free "
                                    "surface, and wherever the particles are off the lattice (there it is the pair "
                                    "repulsion that keeps them apart). The other gradients have no such term: with "
                                    "them s stays at its default")
    re_grad: float = _opt(0.0, lo=0.0, hi=4.0,
                          doc="radius of the 'sqrt' gradient weight [l0]; 0 = the dimension's: 2.3 in 2D, 2.48 in 3D, "
                              "radii at which the loaded square and cubic lattices are stable")
    surface_gradient: str = _opt("plain", choices=("plain", "mirror"),
                                 doc="gradient of a free-surface particle: 'plain' = the same sum as inside (its "
                                     "missing half neighbourhood halves the normal component); 'mirror' = the normal "
                                     "component (along F, eq. 8) doubled, as mirrored neighbours beyond the surface "
                                     "would give (with 'sum' and 'min')")
    surface_pressure: str = _opt("lagged", choices=("zero", "lagged", "normal"),
                                 doc="value of a free-surface (Dirichlet) fluid particle: 'zero' = P = 0 at its "
                                     "centre (the paper's); 'lagged' = P = (l0/2) max(0, -dP/dy), dP/dy its own "
                                     "pressure gradient from the last step's pressures: the zero of the pressure "
                                     "then lies half a spacing above the surface particle, at the water's surface; "
                                     "'normal' = the same along its outward normal e = F/|F| (eq. 8), "
                                     "P = (l0/2) max(0, -e.grad P) (+y where F = 0): half a spacing beyond a "
                                     "surface of any orientation (a sheet running up a wall)")
    collision: bool = _opt(True, doc="pair-collision model for pairs closer than collision_distance")
    collision_distance: float = _opt(0.8, lo=0.0, hi=1.0, doc="collision distance [l0]")
    restitution: float = _opt(0.2, lo=0.0, hi=1.0, doc="restitution coefficient of the collision model")
    collision_stage: str = _opt("predictor", choices=("corrector", "predictor"),
                                doc="when the pair collisions act: 'corrector' = on the corrected velocity, after "
                                    "the pressure solve; 'predictor' = on u* at r*, before it, so the PPE does not "
                                    "answer a close pair's approach with a one-step pressure")
    artificial_viscosity: float = _opt(2e-5, lo=0.0,
                                       doc="extra kinematic viscosity added to nu in the predictor [m^2/s]; "
                                           "damps particle-scale velocity modes")
    artificial_viscosity_scaled: float = _opt(0.0, lo=0.0,
                                              doc="> 0: the artificial viscosity is this x l0 sqrt(2 g H) [m^2/s] (H the "
                                                  "highest water surface at t = 0) in place of model.artificial_viscosity, "
                                                  "so coarse scenes get a damping of the same order at the particle scale "
                                                  "(0.005 gives 2e-5 m^2/s for l0 = 0.002 and H = 0.2 m); 0 = off")
    artificial_viscosity_walls: bool = _opt(False, doc="the artificial viscosity also acts between fluid and wall "
                                                      "particles (a no-slip shear stress); false = fluid pairs only, "
                                                      "so it damps the fluid's own modes without adding wall friction")
    shifting: float = _opt(0.0, lo=0.0, hi=1.0,
                           doc="particle-shifting coefficient (0 = off): dr = -shifting * l0^2 * grad(n)/n0 at r*")


@dataclass(frozen=True)
class Solver:
    cg_tol: float = _opt(1e-10, lo=0.0, lo_open=True, hi=1.0,
                         doc="relative residual tolerance of the PCG (1e-10: docs/studies.md, accuracy and settings)")
    cg_max_iter: int = _opt(2000, lo=1, doc="iteration cap of the PCG")
    precision: str = _opt("f64", choices=("f64", "f32"), doc="floating-point precision")
    skin: float = _opt(0.5, lo=0.0, hi=2.0, doc="neighbour-list skin beyond the largest radius [l0]")
    max_neighbours: int = _opt(0, lo=0, doc="neighbour capacity per particle (0 = automatic)")
    cg_check_every: int = _opt(4, lo=1, hi=64, doc="PCG iterations between convergence checks")
    preconditioner: str = _opt("auto", choices=("auto", "jacobi", "ssor", "dilu", "mg"),
                               doc="PCG preconditioner: 'ssor' (symmetric SOR with Eisenstat's trick; serial "
                                   "loops, i.e. the CPU), 'dilu' (diagonal incomplete factorisation in the same "
                                   "form, relaxed by ilu_alpha; serial loops), 'mg' (aggregation multigrid on the neighbour grid's "
                                   "cells, W-cycle with multicolour Gauss-Seidel sweeps; any backend, the same "
                                   "answer serial or parallel), 'jacobi' (any backend); 'auto' = ssor on the "
                                   "CPU, jacobi elsewhere")
    loops: str = _opt("auto", choices=("auto", "serial", "parallel"),
                      doc="the step's loops: 'auto' = the particle loops serial on the CPU below 60 000 particles "
                          "and the PCG serial on every CPU, all parallel on GPUs; 'serial' or 'parallel' = "
                          "both so (with 'parallel' the CPU's PCG takes 'jacobi' or 'mg')")
    ssor_omega: float = _opt(1.6, lo=0.0, hi=2.0, lo_open=True, hi_open=True,
                             doc="SSOR relaxation factor (0 < omega < 2)")
    ilu_alpha: float = _opt(1.0, lo=0.0, hi=1.0,
                            doc="'dilu' relaxation: 0 = D-ILU (keeps A's diagonal), 1 = modified ILU (keeps "
                                "A's row sums; the fewest iterations on the PPE, docs/performance.md)")
    reorder_every: int = _opt(10, lo=1, doc="steps between re-sorting the PPE rows by height, then x "
                                            "(the order SSOR converges fastest in)")


@dataclass(frozen=True)
class Output:
    frames_every: float = _opt(0.025, lo=0.0, lo_open=True, doc="time between snapshots and frames [s]")
    pressure_min: float = _opt(0.0, doc="colour scale minimum [Pa]")
    pressure_max: float = _opt(3000.0, doc="colour scale maximum [Pa]")
    image_width: int = _opt(800, lo=64, hi=8192, doc="frame width [px]")
    vtk: bool = _opt(False, doc="also write each snapshot as vtk/NNNNNN.vtu and the series vtk/particles.pvd "
                                "(ParaView)")
    probe_filter: float = _opt(0.002, lo=0.0, doc="centred moving-average window of probe pressure [s]")
    discharge_window: float = _opt(0.005, lo=0.0, lo_open=True, doc="differencing interval of V_down [s]")
    discharge_band: float = _opt(2.0, lo=0.1, hi=10.0, doc="width of the flux band at the dam section [l0]")


@dataclass(frozen=True)
class Probe:
    name: str = _opt(REQUIRED, doc="probe name (column prefix in probes.csv)")
    position: list = _opt(REQUIRED, doc="probe point [m]")
    size: float = _opt(0.0, lo=0.0, doc="sensor diameter [m]: 0 = the kernel-weighted mean pressure within re_n of "
                                         "the point (the paper's); > 0 = the mean pressure over the wall face the sensor "
                                         "covers (a segment in 2D, a disc in 3D), the point on a tank face")


@dataclass(frozen=True)
class Case:
    name: str = _opt("case", doc="case name")
    description: str = _opt("", doc="free text")
    domain: Domain = field(default_factory=Domain)
    fluid: Fluid = field(default_factory=Fluid)
    water: tuple = ()      # tuple[Water, ...]
    dam: Dam | None = None
    time: Time = field(default_factory=Time)
    model: Model = field(default_factory=Model)
    solver: Solver = field(default_factory=Solver)
    output: Output = field(default_factory=Output)
    probes: tuple = ()     # tuple[Probe, ...]

    # ---- derived
    @property
    def water_height(self) -> float:
        """H [m]: the highest water surface at t = 0 (above the floor, y = 0)."""
        return max((w.max[1] for w in self.water), default=0.0)

    @property
    def rho_g_h(self) -> float:
        """The pressure scale rho g H [Pa], H = water_height."""
        return self.fluid.rho * self.fluid.gravity * self.water_height

    @property
    def artificial_viscosity(self) -> float:
        """The artificial viscosity [m^2/s]: model.artificial_viscosity_scaled l0 sqrt(2 g H) where that
        coefficient is set, model.artificial_viscosity otherwise."""
        k = self.model.artificial_viscosity_scaled
        if k > 0:
            return k * self.domain.l0 * math.sqrt(2.0 * self.fluid.gravity * self.water_height)
        return self.model.artificial_viscosity

    @property
    def sound_speed(self) -> float:
        """The quasi-compressible PPE's sound speed c = model.sound_speed_factor sqrt(2 g H) [m/s] (0: off)."""
        return self.model.sound_speed_factor * math.sqrt(2.0 * self.fluid.gravity * self.water_height)

    @property
    def acoustic_length(self) -> float:
        """The bulk viscosity's length l = model.acoustic_damping H [m] (zeta = rho c l)."""
        return self.model.acoustic_damping * self.water_height

    @property
    def re_grad(self) -> float:
        """The 'sqrt' gradient weight's radius [l0]: model.re_grad, or where that is 0 the dimension's
        RE_GRAD_STABLE (2.3 on the square lattice, 2.48 on the cubic), a radius at which the lattice
        loaded by the pressure has no growing shear mode (operators.lattice_shear_stiffness)."""
        return self.model.re_grad or RE_GRAD_STABLE[self.domain.dim]

    def resolved(self) -> "Case":
        """The case with model.re_grad = 0 (the dimension's radius) set to the radius it stands for, so
        that two cases which run the same model compare equal. (Not the text case_to_toml writes,
        which spells out every default but keeps a 0 as 0.)"""
        return dataclasses.replace(self, model=dataclasses.replace(self.model, re_grad=self.re_grad))

    @property
    def entry_relaxation(self) -> float:
        """beta_e as the solver applies it: model.entry_relaxation with free_surface = 'flag'; 1 (off) with
        'spp', where every fluid particle is a pressure unknown and none leaves a P = 0 surface."""
        return self.model.entry_relaxation if self.model.free_surface == "flag" else 1.0

    @property
    def dam_face_x(self) -> float:
        """x of the dam plate's downstream face [m] (the discharge section); needs a [dam] table."""
        return self.dam.x + self.dam.thickness_layers * self.domain.l0

    @property
    def wall_thickness(self) -> float:
        """The boundary's thickness, wall_layers + dummy_layers, in metres."""
        return (self.domain.wall_layers + self.domain.dummy_layers) * self.domain.l0

    @property
    def arrival_distance(self) -> float:
        """A probe is reached when a fluid particle off the free surface comes this close: 2 l0 [m]."""
        return 2.0 * self.domain.l0

    @property
    def zdd(self) -> float:
        return self.dam.height if self.dam.zdd < 0 else self.dam.zdd

    def probe_face(self, probe):
        """(axis, face coordinate) of the tank face (x = 0, x = L, floor y = 0, z = 0, z = W) the probe's point
        lies on, or None."""
        lo, hi = self.tank_box()
        tol = 1e-6 * self.domain.l0
        for a in range(self.domain.dim):
            for c in ((lo[a], hi[a]) if a != 1 else (lo[a],)):
                if abs(probe.position[a] - c) <= tol:
                    return a, c
        return None

    def tank_box(self):
        d = self.domain
        hi = [d.tank_length, d.tank_height] + ([d.tank_width] if d.dim == 3 else [])
        return [0.0] * d.dim, hi


TABLES = {"domain": Domain, "fluid": Fluid, "dam": Dam, "time": Time, "model": Model,
          "solver": Solver, "output": Output}
ARRAYS = {"water": Water, "probes": Probe}


# --------------------------------------------------------------------------- validation
def _type_name(t) -> str:
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string",
            list: "an array of numbers"}.get(t, str(t))


def _check_value(key: str, f: dataclasses.Field, value: Any, dim: int | None) -> Any:
    t = f.type if not isinstance(f.type, str) else {"float": float, "int": int, "bool": bool,
                                                      "str": str, "list": list}[f.type]
    m = f.metadata
    if t is bool:
        if not isinstance(value, bool):
            raise CaseError(f"{key} = {value!r}: expected {_type_name(t)}")
    elif t is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise CaseError(f"{key} = {value!r}: expected {_type_name(t)}")
    elif t is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise CaseError(f"{key} = {value!r}: expected {_type_name(t)}")
        value = float(value)
        if not math.isfinite(value):
            raise CaseError(f"{key} = {value!r}: expected a finite number")
    elif t is str:
        if not isinstance(value, str):
            raise CaseError(f"{key} = {value!r}: expected {_type_name(t)}")
    elif t is list:
        if (not isinstance(value, list) or
                not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            raise CaseError(f"{key} = {value!r}: expected an array of numbers")
        value = [float(v) for v in value]
        if dim is not None and len(value) != dim:
            raise CaseError(f"{key} = {value!r}: expected {dim} numbers (domain.dim = {dim})")
        return value
    if m.get("choices") is not None and value not in m["choices"]:
        raise CaseError(f"{key} = {value!r}: expected one of {', '.join(map(repr, m['choices']))}")
    lo, hi = m.get("lo"), m.get("hi")
    if lo is not None and (value < lo or (m["lo_open"] and value == lo)):
        rel = ">" if m["lo_open"] else ">="
        raise CaseError(f"{key} = {value!r}: out of range, expected {rel} {lo}")
    if hi is not None and (value > hi or (m["hi_open"] and value == hi)):
        rel = "<" if m["hi_open"] else "<="
        raise CaseError(f"{key} = {value!r}: out of range, expected {rel} {hi}")
    return value


def _build(cls, key: str, table: Any, dim: int | None):
    if not isinstance(table, dict):
        raise CaseError(f"[{key}] = {table!r}: expected a table")
    known = {f.name: f for f in fields(cls)}
    for k in table:
        if k not in known:
            raise CaseError(f"{key}.{k}: unknown key (expected one of: {', '.join(known)})")
    kwargs = {}
    for name, f in known.items():
        if name in table:
            kwargs[name] = _check_value(f"{key}.{name}", f, table[name], dim)
        elif f.default is REQUIRED:
            raise CaseError(f"{key}.{name}: missing (required)")
    return cls(**kwargs)


def case_from_dict(data: dict) -> Case:
    """Validate a parsed TOML document and build a :class:`Case`."""
    top_scalars = {"name", "description"}
    for k in data:
        if k not in top_scalars and k not in TABLES and k not in ARRAYS:
            raise CaseError(f"{k}: unknown key (expected one of: "
                            f"{', '.join(sorted(top_scalars | set(TABLES) | set(ARRAYS)))})")
    kw: dict[str, Any] = {}
    for k in top_scalars:
        if k in data:
            if not isinstance(data[k], str):
                raise CaseError(f"{k} = {data[k]!r}: expected a string")
            kw[k] = data[k]
    domain = _build(Domain, "domain", data.get("domain", {}), None)
    dim = domain.dim
    kw["domain"] = domain
    for k, cls in TABLES.items():
        if k == "domain" or k not in data:
            continue
        kw[k] = _build(cls, k, data[k], dim)
    for k, cls in ARRAYS.items():
        items = data.get(k, [])
        if not isinstance(items, list):
            raise CaseError(f"{k} = {items!r}: expected an array of tables ([[{k}]])")
        kw[k] = tuple(_build(cls, f"{k}[{i}]", it, dim) for i, it in enumerate(items))
    case = Case(**kw)
    _check_geometry(case)
    return case


def _check_geometry(case: Case) -> None:
    d = case.domain
    lo, hi = case.tank_box()
    eps = 1e-9
    nl = d.wall_layers + d.dummy_layers
    est = 1.0
    for a in range(d.dim):
        est *= (hi[a] - lo[a] + 2 * nl * d.l0) / d.l0
    if est > d.max_particles:
        raise CaseError(f"domain.l0 = {d.l0}: the tank would hold about {est:.3g} particles; expected at most "
                        f"domain.max_particles = {d.max_particles}")
    # the walls stand on the l0 lattice: a tank extent that is not a whole number of l0 would move the far wall
    for key, ext in (("tank_length", d.tank_length), ("tank_width", d.tank_width if d.dim == 3 else None)):
        if ext is not None and abs(ext / d.l0 - round(ext / d.l0)) > 1e-6:
            k = round(ext / d.l0)
            raise CaseError(f"domain.{key} = {ext}: expected a whole number of l0 = {d.l0} (the wall would stand at "
                            f"{math.ceil(ext / d.l0 - 1e-9) * d.l0:.6g} m); for example {k * d.l0:.6g} or "
                            f"{(k + 1) * d.l0:.6g}")
    if not case.water:
        raise CaseError("water: missing, expected at least one [[water]] block")
    for i, w in enumerate(case.water):
        for a in range(d.dim):
            if not (lo[a] - eps <= w.min[a] < w.max[a] <= hi[a] + eps):
                raise CaseError(
                    f"water[{i}]: min = {w.min}, max = {w.max}: expected a block inside the tank "
                    f"{lo}..{hi} with min < max on every axis")
            if w.max[a] - w.min[a] < d.l0 - eps:
                raise CaseError(f"water[{i}]: extent {w.max[a] - w.min[a]} along axis {a} "
                                f"is smaller than l0 = {d.l0}")
    for i in range(len(case.water)):
        for j in range(i + 1, len(case.water)):
            a, b = case.water[i], case.water[j]
            if all(a.min[k] < b.max[k] - eps and b.min[k] < a.max[k] - eps for k in range(d.dim)):
                raise CaseError(f"water[{i}] and water[{j}]: blocks overlap, expected disjoint blocks")
    if case.dam is not None:
        dm = case.dam
        x1 = case.dam_face_x
        if x1 > d.tank_length + eps:
            raise CaseError(f"dam.x = {dm.x}: the plate ends at {x1} beyond tank_length = {d.tank_length}")
        if dm.height > d.tank_height + eps:
            raise CaseError(f"dam.height = {dm.height}: expected <= tank_height = {d.tank_height}")
        for i, w in enumerate(case.water):
            if w.min[0] < x1 - eps and dm.x < w.max[0] - eps and w.min[1] < dm.height - eps:
                raise CaseError(f"water[{i}] and dam: blocks overlap (water x {w.min[0]}..{w.max[0]}, "
                                f"dam x {dm.x}..{x1}), expected disjoint blocks")
    if case.model.surface_n_low > case.model.surface_n_high:
        raise CaseError(f"model.surface_n_low = {case.model.surface_n_low}: expected <= "
                        f"model.surface_n_high = {case.model.surface_n_high}")
    s_default = Model().gradient_self
    if case.model.gradient_self != s_default and case.model.gradient != "sum":
        raise CaseError(f"model.gradient_self = {case.model.gradient_self}: it scales the 'sum' gradient's own-pressure "
                        f"term, expected its default {s_default} with model.gradient = {case.model.gradient!r}")
    if 0.0 < case.model.re_grad < 1.0:
        raise CaseError(f"model.re_grad = {case.model.re_grad}: out of range, expected 0 (the dimension's radius) "
                        f"or 1 <= re_grad <= 4")
    if case.model.re_n > case.model.re_lap:
        raise CaseError(f"model.re_n = {case.model.re_n}: expected <= model.re_lap = {case.model.re_lap}")
    names = [p.name for p in case.probes]
    for i, p in enumerate(case.probes):
        if not p.name:
            raise CaseError(f"probes[{i}].name = '': expected a non-empty name")
        if names.count(p.name) > 1:
            raise CaseError(f"probes[{i}].name = {p.name!r}: expected unique probe names")
        for a in range(d.dim):
            if not (lo[a] - eps <= p.position[a] <= hi[a] + eps):
                raise CaseError(f"probes[{i}].position = {p.position}: expected a point inside the tank {lo}..{hi}")
        if p.size > 0 and case.probe_face(p) is None:
            raise CaseError(f"probes[{i}].size = {p.size}: a sensor needs its position on a tank face (x = {lo[0]}, "
                            f"x = {hi[0]}, y = {lo[1]}" + (f", z = {lo[2]}, z = {hi[2]}" if d.dim == 3 else "")
                            + f"); position = {p.position}")
    if case.time.stop_after_arrival > 0 and not case.probes:
        raise CaseError(f"time.stop_after_arrival = {case.time.stop_after_arrival}: expected a case with a probe "
                        f"(the run ends that long after the water reaches the first probe)")
    if case.time.dt_min > case.time.dt:
        raise CaseError(f"time.dt_min = {case.time.dt_min}: expected <= time.dt = {case.time.dt}")


def load_case(path, overrides: dict | None = None) -> Case:
    """Read a TOML case file; ``overrides`` maps dotted keys (``"dam.T"``) to values."""
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise CaseError(f"{path}: no such case file") from None
    except tomllib.TOMLDecodeError as e:
        raise CaseError(f"{path}: not valid TOML ({e})") from None
    except UnicodeDecodeError as e:
        raise CaseError(f"{path}: not valid TOML (not UTF-8 text: byte {e.start})") from None
    except IsADirectoryError:
        raise CaseError(f"{path}: is a directory, expected a case file") from None
    for key, value in (overrides or {}).items():
        apply_override(data, key, value)
    try:
        return case_from_dict(data)
    except CaseError as e:
        raise CaseError(f"{path}: {e}") from None


def apply_override(data: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    if len(parts) == 1:
        data[key] = value
        return
    if len(parts) == 3 and parts[0] in ARRAYS:          # water.0.max = [...]: an entry of an array table
        items = data.get(parts[0], [])
        if not parts[1].isdigit() or int(parts[1]) >= len(items):
            raise CaseError(f"{key}: expected {parts[0]}.N.KEY with N < {len(items)} (the case has "
                            f"{len(items)} [[{parts[0]}]] entries)")
        items[int(parts[1])][parts[2]] = value
        return
    if len(parts) == 2 and parts[0] in ARRAYS:          # water.jitter = ...: every entry of an array table
        items = data.get(parts[0], [])
        if not items:
            raise CaseError(f"{key}: the case has no [[{parts[0]}]] entries")
        for it in items:
            it[parts[1]] = value
        return
    if len(parts) != 2 or parts[0] not in TABLES:
        raise CaseError(f"{key}: unknown key (expected TABLE.KEY with TABLE one of {', '.join(TABLES)}, "
                        f"or ARRAY.N.KEY with ARRAY one of {', '.join(ARRAYS)})")
    data.setdefault(parts[0], {})[parts[1]] = value


# --------------------------------------------------------------------------- writing back
def case_to_dict(case: Case) -> dict:
    out: dict[str, Any] = {"name": case.name, "description": case.description}
    for k in TABLES:
        v = getattr(case, k)
        if v is not None:
            out[k] = dataclasses.asdict(v)
    for k in ARRAYS:
        out[k] = [dataclasses.asdict(v) for v in getattr(case, k)]
    return out


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(v)


def case_to_toml(case: Case) -> str:
    """The resolved case (every default made explicit) as TOML that :func:`load_case` reads back."""
    d = case_to_dict(case)
    lines = [f"name = {_toml_value(d['name'])}", f"description = {_toml_value(d['description'])}", ""]
    for k in TABLES:
        if k in d:
            lines.append(f"[{k}]")
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in d[k].items()]
            lines.append("")
    for k in ARRAYS:
        for item in d[k]:
            lines.append(f"[[{k}]]")
            lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in item.items()]
            lines.append("")
    return "\n".join(lines)


def reference_rows():
    """(key, type, default, doc) for every option: the case-file reference, docs/cases.md."""
    rows = []
    for tname, cls in list(TABLES.items()) + list(ARRAYS.items()):
        for f in fields(cls):
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            rows.append((f"{tname}.{f.name}", f.type, "required" if default is REQUIRED else default,
                         f.metadata.get("doc", "")))
    return rows


def parse_overrides(items):
    """TABLE.KEY=VALUE strings (the --set options) as a dict of overrides; VALUE is read as TOML, else as text."""
    out = {}
    for item in items:
        if "=" not in item:
            raise CaseError(f"--set {item!r}: expected TABLE.KEY=VALUE")
        k, v = item.split("=", 1)
        try:
            out[k.strip()] = tomllib.loads(f"v = {v.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            out[k.strip()] = v.strip()
    return out

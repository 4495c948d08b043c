"""The constants a time step compiles in, derived from a case in one place.

``Constants.of(case)`` turns the case's options into the numbers and switches the kernels read: the
radii in metres, the lattice sums of the operators (docs/model.md, eqs. 3-6), the pressure equation's
terms (eq. 7 and the quasi-compressible row) and the model's compile-time switches (``ti.static``).
The solver keeps one frozen instance (``MPSSolver.const``) and copies none of it into attributes of
its own, so a derived quantity exists once.
"""

import math
from dataclasses import dataclass

from taichi_mps.case import Case
from taichi_mps.core.operators import gradient_constant, lambda0_lattice, max_lattice_neighbours, n0_lattice

VISCOUS_SAFETY = 0.5      # adaptive dt <= this x l0^2 / (2 D nu)
BODY_FORCE_C = 0.25       # adaptive dt <= this x sqrt(l0 / g)


@dataclass(frozen=True)
class Constants:
    """The kernels' constants (SI units; radii in metres). The dimension and l0 stay on the solver."""
    # ---- radii and lattice sums
    re_n: float              # number density, divergence, F: re_n l0
    re_lap: float            # Laplacian: re_lap l0
    re_grad: float           # pressure gradient ('sqrt' weight: re_grad l0; 'paper': re_n l0)
    re_pass: float           # the larger of re_n and re_lap: a pass that needs both
    cutoff_l0: float         # the neighbour list's cutoff [l0]: the largest radius plus the skin
    n0: float                # eq. 3 on the lattice, re_n
    n0_lap: float            # eq. 3 on the lattice, re_lap
    lam0: float              # eq. 6 on the lattice [m^2]
    c_lap: float             # 2 D / (n0_lap lambda0): the Laplacian's constant (eq. 5)
    c_grad: float            # D / n0: the divergence's (and the paper gradient's) constant (eq. 4)
    c_gradp: float           # the pressure gradient's constant (exact for a linear field on the lattice)
    grad_sqrt: bool          # the 'sqrt' gradient weight (else the paper's W/r^2)
    # ---- fluid and viscosity
    rho: float
    gravity: float
    nu: float                # fluid.nu + the artificial viscosity (Case.artificial_viscosity)
    nu_phys: float           # fluid.nu
    nu_art: float            # the artificial viscosity
    av_fluid_only: bool      # the artificial viscosity acts between fluid pairs only
    dt_viscous: float        # the adaptive dt's viscous limit, VISCOUS_SAFETY l0^2 / (2 D nu)
    dt_body: float           # the adaptive dt's body-force limit, BODY_FORCE_C sqrt(l0 / g)
    # ---- pressure equation
    gamma: float             # eq. 7's density-term weight
    wall_gamma: float        # the same on wall rows
    density_compression_only: bool
    density_interior: bool
    wall_bulk: bool
    wall_neumann: bool       # wall rows: the water's pressure carried through the wall (dP/dn = rho g.n)
    div_relax: float         # beta
    entry_relax: float       # beta_e: the divergence carried in from the free surface
    c_sound: float           # quasi-compressibility's c (0: incompressible)
    acoustic_len: float      # its damping length l
    bulk_relax: float        # m: the bulk viscous stress relaxes over m l/c (0: at once)
    density_memory: bool     # P^n keeps the density term's share of the solution
    zero_negative: bool      # negative_pressure = 'zero'
    spp: bool                # free_surface = 'spp'
    spp_weight: float        # its virtual neighbour's weight / (n0 - n*)
    # ---- free surface
    n_low: float             # surface if n* < n_low
    n_high: float            # surface if n* < n_high and |F| > alpha
    alpha: float
    count_low: float         # surface if fewer neighbours than this (0: off)
    interior_min: int        # surface if fewer interior fluid neighbours than this (0: off)
    # ---- pressure gradient
    gradient_min: bool
    grad_self: float         # s of the 'sum' gradient's own-pressure term s P_i sum r_ij g(r)
    gradient_corrected: bool
    corr_repel: bool
    surface_mirror: bool
    surface_lagged: bool     # surface particles at P = (l0/2) max(0, -dP/dn) of the last pressures
    surface_normal: bool     # ... n their outward normal F/|F| ('normal'), else n = +y ('lagged')
    wall_div_normal: bool    # model.wall_divergence = 'normal': wall pairs add only their normal relative velocity
    wall_div_fluid_only: bool  # model.wall_divergence = 'fluid': that in fluid rows only (wall rows as eq. 4)
    wall_div_slip: bool      # model.wall_divergence = 'slip': wall rows read u*_j - u*_i less the water's slip there
    # ---- corrector's extras
    collision: bool
    col_dist: float
    restitution: float
    collide_early: bool      # collisions on u* before the pressure solve (model.collision_stage = 'predictor')
    shifting: float
    # ---- scene
    has_dam: bool
    has_probes: bool
    x_face: float            # the dam's downstream face, the discharge section (0 without a dam)
    dam_seal: bool           # dam.seal: no fluid below the floor at the plate's slot
    slot_lo: float           # the slot's band, [dam.x - l0, x_face + l0] (0 without a dam)
    slot_hi: float
    band: float              # the discharge band's half width [m]
    sink: float              # the wall's thickness: a dam particle below -sink has left

    @classmethod
    def of(cls, case: Case) -> "Constants":
        d, m, fl = case.domain, case.model, case.fluid
        D, l0 = d.dim, d.l0
        grad_sqrt = m.gradient_weight == "sqrt"
        re_grad_l0 = case.re_grad if grad_sqrt else m.re_n
        re_grad = re_grad_l0 * l0
        n0 = n0_lattice(D, m.re_n, 1.0)
        n0_lap = n0_lattice(D, m.re_lap, 1.0)
        lam0 = lambda0_lattice(D, m.re_lap, 1.0) * l0 ** 2
        av = case.artificial_viscosity
        nu = fl.nu + av
        nu_limit = l0 ** 2 / (2 * D * nu) if nu > 0 else math.inf
        return cls(
            re_n=m.re_n * l0, re_lap=m.re_lap * l0, re_grad=re_grad,
            re_pass=max(m.re_n, m.re_lap) * l0,
            cutoff_l0=max(m.re_n, m.re_lap, re_grad_l0) + case.solver.skin,
            n0=n0, n0_lap=n0_lap, lam0=lam0,
            c_lap=2.0 * D / (n0_lap * lam0), c_grad=D / n0,
            c_gradp=gradient_constant(D, m.gradient_weight, re_grad / l0) / l0 if grad_sqrt else D / n0,
            grad_sqrt=grad_sqrt,
            rho=fl.rho, gravity=fl.gravity, nu=nu, nu_phys=fl.nu, nu_art=av,
            av_fluid_only=av > 0 and not m.artificial_viscosity_walls,
            dt_viscous=VISCOUS_SAFETY * nu_limit,
            dt_body=BODY_FORCE_C * math.sqrt(l0 / fl.gravity) if fl.gravity > 0 else math.inf,
            gamma=m.gamma, wall_gamma=m.gamma if m.wall_gamma < 0 else m.wall_gamma,
            density_compression_only=m.density_source == "compression",
            density_interior=m.density_source == "interior",
            wall_bulk=m.wall_unknowns == "bulk",
            wall_neumann=m.wall_pressure == "neumann",
            div_relax=m.divergence_relaxation, entry_relax=case.entry_relaxation,
            c_sound=case.sound_speed, acoustic_len=case.acoustic_length, density_memory=m.density_memory,
            bulk_relax=m.bulk_relaxation if case.sound_speed > 0.0 else 0.0,
            zero_negative=m.negative_pressure == "zero", spp=m.free_surface == "spp",
            spp_weight=m.spp_weight,
            n_low=m.surface_n_low * n0, n_high=m.surface_n_high * n0, alpha=m.surface_alpha,
            count_low=m.surface_count * max_lattice_neighbours(D, m.re_n, 1.0),
            interior_min=m.surface_interior_min,
            gradient_min=m.gradient == "min",
            grad_self=m.gradient_self,
            gradient_corrected=m.gradient in ("corrected", "corrected_min"),
            corr_repel=m.gradient == "corrected_min",
            surface_mirror=m.surface_gradient == "mirror",
            surface_lagged=m.surface_pressure in ("lagged", "normal"),
            surface_normal=m.surface_pressure == "normal",
            wall_div_normal=m.wall_divergence != "full",
            wall_div_fluid_only=m.wall_divergence == "fluid",
            wall_div_slip=m.wall_divergence == "slip",
            collision=m.collision, col_dist=m.collision_distance * l0, restitution=m.restitution,
            collide_early=m.collision and m.collision_stage == "predictor",
            shifting=m.shifting,
            has_dam=case.dam is not None, has_probes=len(case.probes) > 0,
            x_face=case.dam_face_x if case.dam is not None else 0.0,
            dam_seal=case.dam is not None and case.dam.seal,
            slot_lo=case.dam.x - l0 if case.dam is not None else 0.0,
            slot_hi=case.dam_face_x + l0 if case.dam is not None else 0.0,
            band=case.output.discharge_band * l0, sink=case.wall_thickness,
        )

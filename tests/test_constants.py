"""The step's constants are derived from the case once (core/constants.py), against hand values."""
import dataclasses
import math

import pytest

from taichi_mps.case import RE_GRAD_STABLE, case_from_dict
from taichi_mps.core.constants import BODY_FORCE_C, VISCOUS_SAFETY, Constants
from taichi_mps.core.operators import lattice_shear_stiffness
from taichi_mps.core.solver import MPSSolver

from helpers import block_case


def W(r, re):
    return re / (0.85 * r + 0.15 * re) - 1.0


def test_constants_of_the_default_2d_case_equal_hand_values():
    l0 = 0.01
    k = Constants.of(block_case((0, 0), (0.1, 0.1), l0=l0))
    # re_n = re_lap = 2.1: 4 neighbours at 1, 4 at sqrt 2, 4 at 2 (hand lattice sum, test_operators)
    n0 = 4 * (W(1, 2.1) + W(2 ** 0.5, 2.1) + W(2, 2.1))
    lam0 = 4 * (W(1, 2.1) * 1 + W(2 ** 0.5, 2.1) * 2 + W(2, 2.1) * 4) / n0 * l0 ** 2
    # rel 1e-14: the same sums in another order
    assert k.n0 == pytest.approx(n0, rel=1e-14) and k.n0_lap == pytest.approx(n0, rel=1e-14)
    assert k.lam0 == pytest.approx(lam0, rel=1e-14)
    assert k.c_lap == pytest.approx(4 / (n0 * lam0), rel=1e-14)
    assert k.c_grad == pytest.approx(2 / n0, rel=1e-14)
    assert (k.re_n, k.re_lap, k.re_grad) == pytest.approx((0.021, 0.021, 0.023), rel=1e-15)
    assert k.re_pass == pytest.approx(0.021, rel=1e-15)
    assert k.cutoff_l0 == pytest.approx(2.3 + 0.5, rel=1e-15)     # re_grad plus the skin
    nu = 1e-6 + 2e-5                                                # fluid.nu + artificial viscosity
    assert k.nu == pytest.approx(nu, rel=1e-15)
    assert k.dt_viscous == pytest.approx(VISCOUS_SAFETY * l0 ** 2 / (2 * 2 * nu), rel=1e-15)
    assert k.dt_body == pytest.approx(BODY_FORCE_C * math.sqrt(l0 / 9.81), rel=1e-15)
    # the default model's switches
    assert k.grad_sqrt and k.zero_negative and k.density_interior and k.av_fluid_only
    assert not (k.gradient_min or k.gradient_corrected or k.surface_mirror or k.spp or k.has_dam)
    assert k.n_low == pytest.approx(0.8 * n0, rel=1e-14) and k.n_high == pytest.approx(0.97 * n0, rel=1e-14)
    # the pressure model's defaults: entering particles relaxed at beta_e = 0.1, collisions on u* at 0.8 l0
    assert k.entry_relax == 0.1 and k.collide_early and k.col_dist == pytest.approx(0.8 * l0, rel=1e-15)


def test_entry_relaxation_is_off_where_every_fluid_particle_is_an_unknown():
    # with the space potential particle no fluid particle is a P = 0 particle, so none enters the unknowns
    # and the relaxation has nothing to act on: the solver gets beta_e = 1 (and compiles none of it)
    spp = Constants.of(block_case((0, 0), (0.1, 0.1), l0=0.01, model__free_surface="spp",
                                  model__entry_relaxation=0.3))
    flag = Constants.of(block_case((0, 0), (0.1, 0.1), l0=0.01, model__entry_relaxation=0.3))
    assert spp.entry_relax == 1.0 and flag.entry_relax == 0.3


def test_options_reach_the_constants():
    case = block_case((0, 0), (0.1, 0.1), l0=0.01, model__gradient="min", model__gradient_weight="paper",
                      model__surface_gradient="mirror", model__wall_gamma=-1.0, model__gamma=0.02)
    k = Constants.of(case)
    assert k.gradient_min and k.surface_mirror and not k.grad_sqrt
    assert k.re_grad == k.re_n and k.c_gradp == k.c_grad        # the paper's gradient: re_n and D/n0
    assert k.wall_gamma == 0.02                                   # negative: the same as gamma
    assert k.cutoff_l0 == pytest.approx(2.1 + 0.5, rel=1e-15)


def test_the_solver_keeps_one_frozen_copy():
    s = MPSSolver(block_case((0, 0), (0.1, 0.1), l0=0.02))
    assert s.const == Constants.of(s.case)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.const.rho = 1.0
    # no constant is copied into an attribute of the solver's own
    copied = {f.name for f in dataclasses.fields(Constants)} & set(vars(s))
    assert not copied, copied


def test_scaled_artificial_viscosity_is_its_coefficient_times_l0_and_the_velocity_scale():
    # model.artificial_viscosity_scaled = 0.005 at l0 = 0.002 under a 0.2 m column: 0.005 x 0.002 x
    # sqrt(2 x 9.81 x 0.2) = 1.981e-5 m^2/s, in place of model.artificial_viscosity (exact up to round-off)
    case = block_case((0, 0), (0.1, 0.2), l0=0.002, model__artificial_viscosity_scaled=0.005,
                      model__artificial_viscosity=1.0)
    k = Constants.of(case)
    expect = 0.005 * 0.002 * math.sqrt(2 * 9.81 * 0.2)
    assert k.nu_art == pytest.approx(expect, rel=1e-14) and k.nu == pytest.approx(1e-6 + expect, rel=1e-14)
    assert k.dt_viscous == pytest.approx(VISCOUS_SAFETY * 0.002 ** 2 / (4 * (1e-6 + expect)), rel=1e-14)
    # it scales with l0; off (0) leaves model.artificial_viscosity as it is
    coarse = Constants.of(block_case((0, 0), (0.1, 0.2), l0=0.01, model__artificial_viscosity_scaled=0.005))
    assert coarse.nu_art == pytest.approx(5 * expect, rel=1e-14)
    assert Constants.of(block_case((0, 0), (0.1, 0.2), l0=0.01)).nu_art == 2e-5


@pytest.mark.parametrize("dim", [2, 3])
def test_the_gradient_radius_is_the_dimensions_stable_one_unless_set(dim):
    """model.re_grad = 0 (the default) takes the dimension's radius, 2.3 l0 on the square lattice and
    2.48 l0 on the cubic: at it the uniformly loaded lattice has no growing mode, while the other
    dimension's radius has one (operators.lattice_shear_stiffness, exact lattice sums); a radius set
    in the case is kept."""
    def constants(**model):
        return Constants.of(case_from_dict({"domain": {"dim": dim, "l0": 0.01}, "model": model,
                                            "water": [{"min": [0.0] * dim, "max": [0.1] * dim}]}))
    k = constants()
    r = RE_GRAD_STABLE[dim]
    assert r == {2: 2.3, 3: 2.48}[dim]
    assert k.re_grad == pytest.approx(r * 0.01, rel=1e-15)
    assert k.cutoff_l0 == pytest.approx(r + 0.5, rel=1e-15)
    assert lattice_shear_stiffness(dim, "sqrt", r) > 0.005
    assert lattice_shear_stiffness(dim, "sqrt", RE_GRAD_STABLE[5 - dim]) < -0.05
    k26 = constants(re_grad=2.6)
    assert k26.re_grad == pytest.approx(0.026, rel=1e-15)

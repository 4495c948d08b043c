"""Physics against exact values and data, at CI resolution (tolerances stated per test)."""
import numpy as np
import pytest

from taichi_mps.analysis.measures import dam_break_validation, load_validation
from taichi_mps.core.solver import MPSSolver

from helpers import case_file

RHO_G_H = 1000.0 * 9.81 * 0.2


@pytest.fixture(scope="module")
def dam_break_008():
    s = MPSSolver(case_file("dam_break_2d", **{"domain.l0": 0.008}))
    return s, dam_break_validation(s, load_validation(), a=0.1)


def test_dam_break_front_inside_the_published_band(dam_break_008):
    # l0 = 0.008 (12 x 25 particles in the column): the band of M&M, K&O experiment and
    # original MPS, widened by 5 % on each side as at full resolution; measured at l0 = 0.008
    # every point lies inside with at least 4 % of the band's width to spare.
    _, r = dam_break_008
    assert len(r["front"]) == 11
    for T, Z, lo, hi, *_ in r["front"]:
        assert lo <= Z <= hi, (T, Z, lo, hi)


def test_dam_break_residual_height_within_10_percent(dam_break_008):
    # Martin & Moyce residual height up to tau = 2, 10 % as at full resolution
    _, r = dam_break_008
    assert len(r["height"]) == 9
    for tau, H, H_mm in r["height"]:
        assert abs(H / H_mm - 1) <= 0.10, (tau, H, H_mm)


def test_dam_break_conserves_fluid(dam_break_008):
    s, _ = dam_break_008
    o = s.last
    assert o["n_fluid_active"] + o["n_escaped"] == s.counts()["n_fluid"]


@pytest.fixture(scope="module")
def still_tank():
    """0.4 x 0.2 m of water at rest, l0 = 0.004 (100 x 50 particles), to t = 1 s (issue bar: l0 = 0.002,
    'the test may use 0.004')."""
    s = MPSSolver(case_file("hydrostatic_2d", **{"domain.l0": 0.004}))
    ps = []
    while s.t < 1.0 - 1e-9:
        o = s.step()
        if s.t > 0.8:
            ps.append(o["probe_p"][0])
    return s, np.array(ps), o


def test_still_tank_floor_pressure_within_3_percent(still_tank):
    # mean floor-centre pressure over the last 0.2 s against rho g H (the bar: 3 %); measured -0.x %
    _, ps, _ = still_tank
    assert abs(ps.mean() / RHO_G_H - 1) < 0.03


def test_still_tank_no_particle_crosses_a_wall(still_tank):
    s, _, o = still_tank
    x = s.x.to_numpy()[s.parts.kind == 0]
    assert o["n_escaped"] == 0
    assert x[:, 0].min() > 0 and x[:, 0].max() < 0.4 and x[:, 1].min() > 0


def test_still_tank_stays_still(still_tank):
    # the bar: largest fluid speed at t = 1 s below 0.05 m/s
    _, _, o = still_tank
    assert o["umax"] < 0.05


def test_still_tank_stays_still_for_3_s():
    """The slow free-surface mode (docs/model.md, 'the still tank does not stay still for ever'): with the
    paper's radius and no artificial viscosity (re_lap = 3.1 l0) this tank (l0 = 0.008) moves at
    0.12 m/s by 2.5 s and 0.19 m/s by 3 s; with the defaults (re_lap = 2.1 l0, 2e-5 m^2/s of
    artificial viscosity on fluid pairs) it was measured at 0.002-0.005 m/s up to 10 s. Bars:
    largest speed over the last 0.5 s below 0.02 m/s (four times the measured largest, well under
    the 0.05 m/s still-tank bar), floor pressure within 1 % of rho g H (measured -0.3 %)."""
    s = MPSSolver(case_file("hydrostatic_2d", **{"domain.l0": 0.008}))
    umax, ps = 0.0, []
    while s.t < 3.0 - 1e-9:
        o = s.step()
        if s.t > 2.5:
            umax = max(umax, o["umax"])
            ps.append(o["probe_p"][0])
    assert umax < 0.02
    assert abs(np.mean(ps) / RHO_G_H - 1) < 0.01


def test_open_top_splash_falls_back_and_far_particles_are_counted_as_escaped():
    # three lone fluid particles: above the wall top (inside the ceiling) it stays and falls
    # under gravity exactly (no neighbours); above the ceiling (3 x 0.4 m) and beyond the right
    # wall (x > 0.4 + (5 + 4) l0) they are deactivated and counted
    from helpers import block_case
    s = MPSSolver(block_case((0.0, 0.0), (0.1, 0.05), l0=0.01))
    x, v = s.x.to_numpy(), s.v.to_numpy()
    fl = np.nonzero(s.parts.kind == 0)[0]
    a, b, c = fl[-1], fl[-2], fl[-3]
    x[a], x[b], x[c] = (0.2, 0.45), (0.2, 1.25), (0.5, 0.45)
    v[a] = (0.0, 1.0)
    s.x.from_numpy(x)
    s.v.from_numpy(v)
    for _ in range(10):
        o = s.step()
    act = s.active.to_numpy()
    assert act[a] == 1 and act[b] == 0 and act[c] == 0
    assert o["n_escaped"] == 2
    t = 10 * s.dt
    y_exact = 0.45 + 1.0 * t - 9.81 * s.dt ** 2 * 55   # semi-implicit Euler: sum of k g dt^2, k = 1..10
    assert s.x.to_numpy()[a, 1] == pytest.approx(y_exact, abs=1e-12)

"""3D physics at coarse resolution, from the same solver code with D = 3 (tolerances per test)."""
import numpy as np

from taichi_mps.analysis.measures import surge_front
from taichi_mps.core.solver import MPSSolver

from helpers import case_file

RHO_G_H = 1000.0 * 9.81 * 0.15       # hydrostatic_3d: 0.15 m of water


def test_3d_still_tank_floor_pressure_within_2_percent():
    # 20 x 12 x 8 particles (l0 = 0.0125), dt = 2e-4 s, to t = 0.3 s: the floor-centre probe's mean
    # over the last 0.1 s against rho g H. Measured -0.3 %; 2 % leaves room for the probe's
    # kernel average over a coarse lattice. Nothing may leave the tank.
    s = MPSSolver(case_file("hydrostatic_3d", **{"domain.l0": 0.0125, "time.dt": 2e-4}))
    ps = []
    while s.t < 0.3 - 1e-9:
        o = s.step()
        if s.t > 0.2:
            ps.append(o["probe_p"][0])
    assert abs(np.mean(ps) / RHO_G_H - 1) < 0.02
    assert o["n_escaped"] == 0 and o["n_fluid_active"] == s.counts()["n_fluid"]


def _fronts(name, l0, times):
    s = MPSSolver(case_file(name, **{"domain.l0": l0, "solver.precision": "f64", "solver.cg_tol": 1e-8,
                                     "time.dt": 1e-4, "time.adaptive": True}))
    out = []
    for t in times:
        while s.t < t - 1e-12:
            s.adapt_dt(s.step())
        out.append(surge_front(s.snapshot(), l0, s.const.re_n))
    return np.array(out), s


def test_3d_dam_break_front_within_10_percent_of_2d():
    # the instantaneous break in the 0.1 m wide tank (8 x 16 x 8 particles, l0 = 0.0125) against the
    # 2D scene at the same l0: the side walls add friction and the water is free to move across, so
    # the fronts need not be equal; measured within 9.1 % at t = 0.05-0.2 s (-0.7, 2.1, 2.2, 9.1 %;
    # with re_lap = 3.1 and no artificial viscosity within 7 %, the largest at 0.15 s)
    times = (0.05, 0.1, 0.15, 0.2)
    f2, _ = _fronts("dam_break_2d", 0.0125, times)
    f3, s3 = _fronts("dam_break_3d", 0.0125, times)
    assert np.all(np.abs(f3 / f2 - 1) < 0.10), (f2, f3)
    assert s3.last["n_fluid_active"] + s3.last["n_escaped"] == s3.counts()["n_fluid"]
    assert f3[-1] > 2.5 * 0.1        # the front has run out well past the column's width

"""The optimised step against plain references: SSOR against Jacobi PCG on a moving scene, and the
grid-searched probes against a brute-force sum over all particles."""
import numpy as np
import pytest

from helpers import case_file
from taichi_mps.core.kinds import DUMMY, FLUID
from taichi_mps.core.operators import weight
from taichi_mps.core.solver import MPSSolver


def _run(pre, steps=60):
    # the gradual dam break at a coarse l0, CG solved far below the physics' sensitivity
    case = case_file("gradual_dam_2d", **{"domain.l0": 0.008, "solver.preconditioner": pre,
                                         "solver.cg_tol": 1e-12, "time.dt": 5e-4})
    s = MPSSolver(case)
    for _ in range(steps):
        o = s.step()
        assert o["cg_converged"]
    return s


@pytest.fixture(scope="module")
def jacobi_run():
    return _run("jacobi")


@pytest.mark.parametrize("pre", ["ssor", "dilu", "mg"])
def test_ssor_and_multigrid_steps_equal_the_jacobi_step(jacobi_run, pre):
    """The preconditioners solve the same PPE to a relative residual of 1e-12, so after 60 steps
    (0.03 s, the water falling and the dam moving) positions may differ only by round-off carried
    through the solve: 1e-9 m is 1e-7 l0; pressures within 1e-6 of their scale rho g H."""
    a, b = jacobi_run, _run(pre)
    assert a.pcg.preconditioner == "jacobi" and b.pcg.preconditioner == pre
    act = a.active.to_numpy().astype(bool)
    assert np.array_equal(act, b.active.to_numpy().astype(bool))
    dx = np.abs(a.x.to_numpy()[act] - b.x.to_numpy()[act]).max()
    dp = np.abs(a.p.to_numpy()[act] - b.p.to_numpy()[act]).max()
    assert dx < 1e-9, dx
    assert dp < 1e-6 * 1000 * 9.81 * 0.2, dp


def test_multigrid_step_is_the_same_in_parallel_and_serial_loops():
    """With the multigrid the whole step is gathers in a fixed order, so 40 steps with parallel
    particle loops and the parallel PCG give the same positions, pressures and velocities, bit for
    bit, as the serial loops; and the rows are numbered in the multigrid's colour order, each row's
    entries within the 3 x 3 cells around its own."""
    from taichi_mps.core.multigrid import row_order
    out = []
    for serial in (True, False):
        case = case_file("gradual_dam_2d", **{"domain.l0": 0.008, "solver.preconditioner": "mg"})
        s = MPSSolver(case, serial=serial)
        assert s.pcg.serial == serial
        for _ in range(40):
            assert s.step()["cg_converged"]
        out.append(s)
    a, b = out
    for f in ("x", "p", "v"):
        assert np.array_equal(getattr(a, f).to_numpy(), getattr(b, f).to_numpy()), f
    m = a.pcg.nrows[None]
    cells = a.pcg.mg.agg_v.to_numpy()[:m]
    assert np.array_equal(row_order(cells, a.grid.dims), np.arange(m))
    col, beg, uend = a.pcg.col.to_numpy(), a.pcg.beg.to_numpy()[:m], a.pcg.uend.to_numpy()[:m]
    nlo, ubeg = a.pcg.nlo.to_numpy()[:m], a.pcg.ubeg.to_numpy()[:m]
    for r in range(m):
        js = np.concatenate([col[beg[r]:beg[r] + nlo[r]], col[ubeg[r]:uend[r]]])
        assert (np.abs(cells[js] - cells[r]) <= 1).all()


def test_rows_in_order_are_numbered_the_same_by_the_parallel_prefix_sum():
    """The rows of SSOR and Jacobi follow ``order``: with parallel loops the numbering comes from a
    prefix sum over blocks of it, and must give the sequential pass's rows and matrix segments
    exactly. A shuffled order (blocks of 256 cut through the unknowns anywhere) on the first step of
    the gradual dam break at l0 = 0.004 (more than 256 x 10 particles)."""
    got = []
    perm = None
    for serial in (True, False):
        case = case_file("gradual_dam_2d", **{"domain.l0": 0.004, "solver.preconditioner": "jacobi"})
        s = MPSSolver(case, serial=serial)
        assert s.serial == serial and s.n > 2560
        if perm is None:
            perm = np.random.default_rng(3).permutation(s.n).astype(np.int32)
        s.order.from_numpy(perm)
        s.neighbours(s.dt)
        s.predictor(s.dt, s.dt)
        s.density_surface()
        s.assemble(s.dt)
        m = s.pcg.nrows[None]
        got.append([m] + [f.to_numpy()[:k] for f, k in ((s.row_of, s.n), (s.part_of, m), (s.pcg.beg, m),
                                                          (s.pcg.uend, m), (s.pcg.nlo, m), (s.pcg.ubeg, m))])
    a, b = got
    assert a[0] == b[0] > 1000
    for u, v in zip(a[1:], b[1:]):
        assert np.array_equal(u, v)
    assert (a[1] >= -1).all() and np.array_equal(np.sort(a[1][a[1] >= 0]), np.arange(a[0]))


def test_probes_equal_brute_force_sum():
    s = _run("auto", steps=20)
    snap = s.snapshot()
    x, p, kind, act = snap["x"], snap["p"], snap["kind"], snap["active"]
    s.probes()
    got = s.stats.to_numpy()
    from taichi_mps.core.solver import N_STATS
    for q, pr in enumerate(s.case.probes):
        xq = np.array(pr.position)
        use = act & (kind != DUMMY)
        d = np.linalg.norm(x[use] - xq, axis=1)
        w = weight(d, s.const.re_n)
        expect = (w * p[use]).sum() / w.sum() if w.sum() > 0 else 0.0
        assert got[N_STATS + q] == pytest.approx(expect, rel=1e-12, abs=1e-9), pr.name
        fl = act & (kind == FLUID)
        dmin = np.linalg.norm(x[fl] - xq, axis=1).min()
        if dmin < s.grid.cell:        # the grid search sees every particle nearer than a cell
            assert got[N_STATS + s.n_pr + q] == pytest.approx(dmin, rel=1e-12), pr.name
        else:
            assert got[N_STATS + s.n_pr + q] >= s.grid.cell

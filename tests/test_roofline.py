"""The roofline's inputs against brute force: the neighbour-list entries and the PPE's stored
entries it reads off a solver, and its copy kernel."""
import numpy as np

from helpers import case_file
from taichi_mps.apps.roofline import mg_cycle_bytes, sizes, solve_bytes, stream_copy
from taichi_mps.core.solver import MPSSolver


def test_sizes_count_the_ppe_entries_and_list_entries_by_brute_force():
    """After a step of the gradual dam break at l0 = 0.008: the off-diagonal entries are the ordered
    pairs of distinct unknowns closer than re_lap (every such pair is one stored entry, the
    participating Dirichlet neighbours only add to the diagonal), and the list entries are the pairs
    the list holds. Integer counts, so exact."""
    case = case_file("gradual_dam_2d", **{"domain.l0": 0.008, "time.dt": 5e-4})
    s = MPSSolver(case)
    for _ in range(3):
        s.step()
    got = sizes(s)
    x = s.x.to_numpy()
    row = s.row_of.to_numpy()
    act = s.active.to_numpy() != 0
    unk = np.flatnonzero((row >= 0) & act)
    d = np.linalg.norm(x[unk][:, None, :] - x[unk][None, :, :], axis=-1)
    re = case.model.re_lap * case.domain.l0
    pairs = int(((d < re) & (d > 0)).sum())
    assert got["rows"] == len(unk)
    assert got["nnz"] == pairs
    count = s.grid.count.to_numpy()
    assert got["entries"] == int(count[act].sum()) > 0
    # the solve's model grows with the matrix: one more stored entry costs one value and one index
    more = dict(got, nnz=got["nnz"] + 1)
    for pre in ("ssor", "jacobi"):
        assert solve_bytes(more, 8, pre) > solve_bytes(got, 8, pre)


def test_multigrid_cycle_traffic_counts_every_visit_of_the_particle_rows():
    """The multigrid cycle reads the particle rows' matrix once per sweep and per residual: with the
    W-cycle on the two finest levels that is one forward sweep, one residual and one backward sweep
    per application, so three passes, and one prolongation; the cell levels, each a quarter of the
    one above or less, add less than the particle rows do."""
    case = case_file("gradual_dam_2d", **{"domain.l0": 0.008, "time.dt": 5e-4, "solver.preconditioner": "mg"})
    s = MPSSolver(case)
    s.step()
    got = sizes(s)
    R = 8
    fine = got["nnz"] * (R + 4) + got["rows"] * (R + 12) + 3 * got["rows"] * R
    cyc = mg_cycle_bytes(s.pcg.mg, got, R)
    from taichi_mps.core.multigrid import POST, PRE, RESTRICT
    sched = s.pcg.mg.sched_full.to_numpy()
    on_rows = sched[sched[:, 1] == 0, 0]
    assert sorted(on_rows[np.isin(on_rows, (PRE, POST, RESTRICT))]) == sorted([PRE, RESTRICT, POST])
    cells = cyc - 3 * fine - got["rows"] * (2 * R + 4)
    assert 0 < cells < 3 * fine


def test_stream_copy_moves_the_array_and_reports_a_bandwidth():
    bw = stream_copy(1 << 20, 8, repeats=3)
    assert set(bw) == {"serial", "parallel"}
    assert all(np.isfinite(v) and v > 0 for v in bw.values())

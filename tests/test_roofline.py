"""The roofline's inputs against brute force: the neighbour-list entries and the PPE's stored
entries it reads off a solver, and its copy kernel."""
import numpy as np

from helpers import case_file
from taichi_mps.apps.roofline import mg_cycle_bytes, sizes, solve_bytes, stream_copy
from taichi_mps.core.solver import MPSSolver


def test_sizes_count_the_ppe_entries_by_brute_force():
    """The gradual dam break at l0 = 0.008, three steps on, then the stages of a fourth up to the
    PPE's assembly (at r*): the stored off-diagonal entries are the ordered pairs of distinct
    unknowns closer than re_lap at r* (each such pair is one entry; the Dirichlet neighbours only add
    to the diagonal). Integer counts, so exact."""
    case = case_file("gradual_dam_2d", **{"domain.l0": 0.008, "time.dt": 5e-4})
    s = MPSSolver(case)
    for _ in range(3):
        s.step()
    s.neighbours(s.dt)
    s.predictor(s.dt, s.t + s.dt)
    s.density_surface()
    s.assemble(s.dt)
    got = sizes(s)
    x = s.x.to_numpy()
    row = s.row_of.to_numpy()
    act = s.active.to_numpy() != 0
    unk = np.flatnonzero((row >= 0) & act)
    d = np.linalg.norm(x[unk][:, None, :] - x[unk][None, :, :], axis=-1)
    re = case.model.re_lap * case.domain.l0
    assert got["rows"] == len(unk) > 100
    assert got["nnz"] == int(((d < re) & (d > 0)).sum())
    # the passes' lists: the rows and the fluid are among the particles near fluid (the grid's wet
    # mark), the only ones with lists; here most of the wall stands dry above the water
    assert got["entries_rows"] <= got["entries_wet"] and got["entries_fluid"] <= got["entries_wet"]
    assert got["entries_wet"] == got["entries"]
    assert (s.grid.wet.to_numpy() != 0).sum() < ((s.kind.to_numpy() != 2) & act).sum()
    # the solve's model grows with the matrix: one more stored entry costs one value and one index
    more = dict(got, nnz=got["nnz"] + 1)
    for pre in ("ssor", "jacobi"):
        assert solve_bytes(more, 8, pre) - solve_bytes(got, 8, pre) >= 12


def test_multigrid_cycle_traffic_reads_the_particle_rows_twice():
    """One multigrid cycle on the particle rows: the forward sweep from zero reads the lower
    triangle, the residual it restricts the upper one, the backward sweep the whole matrix, so two
    matrix passes in all (with the W-cycle on the two finest levels the rows are visited once per
    cycle), and one prolongation; the cell levels, each a quarter of the one above or less, add
    less than the particle rows do."""
    from taichi_mps.apps.roofline import matrix_pass
    from taichi_mps.core.multigrid import POST, PRE, PROLONG, RESTRICT
    case = case_file("gradual_dam_2d", **{"domain.l0": 0.008, "time.dt": 5e-4, "solver.preconditioner": "mg"})
    s = MPSSolver(case)
    s.step()
    got = sizes(s)
    R = 8
    sched = s.pcg.mg.sched_full.to_numpy()
    on_rows = sorted(sched[sched[:, 1] == 0, 0])
    assert on_rows == sorted([PRE, RESTRICT, PROLONG, POST])
    vec = 3 * got["rows"] * R
    rows_part = (2 * (matrix_pass(got, R, 0.5) + vec) + matrix_pass(got, R) + vec + got["rows"] * (2 * R + 4))
    assert abs(2 * matrix_pass(got, R, 0.5) - matrix_pass(got, R)) == got["rows"] * R   # the diagonal, read per pass
    cells = mg_cycle_bytes(s.pcg.mg, got, R) - rows_part
    assert 0 < cells < rows_part


def test_stream_copy_moves_the_array_and_reports_a_bandwidth():
    bw = stream_copy(1 << 20, 8, repeats=3)
    assert set(bw) == {"serial", "parallel"}
    assert all(np.isfinite(v) and v > 0 for v in bw.values())

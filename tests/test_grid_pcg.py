"""Binning against brute force; the PCG against a dense solve."""
import functools

import numpy as np
import pytest
import taichi as ti

from taichi_mps.core.grid import NeighbourGrid
from taichi_mps.core.pcg import PCG


@pytest.mark.parametrize("dim", [2, 3])
def test_neighbours_equal_brute_force(dim):
    rng = np.random.default_rng(dim)
    n = 1500 if dim == 2 else 2500
    x = rng.random((n, dim)) * 0.1
    kind = rng.integers(0, 3, n).astype(np.int32)
    kind[(kind == 0) & (x[:, 0] > 0.04)] = 1         # fluid in the left part only: the right stays dry
    active = (rng.random(n) > 0.1).astype(np.int32)
    cutoff = 0.012
    xf = ti.Vector.field(dim, ti.f64, n)
    kf = ti.field(ti.i32, n)
    af = ti.field(ti.i32, n)
    xf.from_numpy(x)
    kf.from_numpy(kind)
    af.from_numpy(active)
    grids = []
    for serial in (True, False):
        g = NeighbourGrid(dim, n, [0.0] * dim, [0.1] * dim, cutoff, 256, ti.f64, serial=serial)
        g.build(xf, af, kf)
        grids.append(g)
    # the parallel build (blocked prefix sum over 81 / 729 cells, atomic scatter, each cell then
    # sorted by index) gives the serial counting sort's arrays exactly
    for f in ("cell_start", "sorted", "count", "nbr", "wet"):
        assert np.array_equal(getattr(grids[0], f).to_numpy(), getattr(grids[1], f).to_numpy()), f
    g = grids[1]
    # wet: the active non-dummies whose cell is within two cells, along every axis, of a cell
    # holding active fluid (brute force over the cell coordinates)
    dims = np.array(g.dims)
    cell = np.clip(np.floor(x / g.cell).astype(int), 0, dims - 1)
    fluid_cells = cell[(active == 1) & (kind == 0)]
    cheb = np.abs(cell[:, None, :] - fluid_cells[None, :, :]).max(-1).min(1)
    want_wet = (active == 1) & (kind != 2) & (cheb <= 2)
    assert np.array_equal(g.wet.to_numpy() == 1, want_wet)
    assert 0 < want_wet.sum() < ((active == 1) & (kind != 2)).sum()
    assert g.overflow[None] == 0
    cnt = g.count.to_numpy()
    nbr = g.nbr.to_numpy()
    d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(-1)
    for i in range(n):
        if not want_wet[i]:
            assert cnt[i] == 0
            continue
        want = set(np.nonzero((d2[i] < cutoff ** 2) & (active == 1))[0]) - {i}
        got = list(nbr[i, :cnt[i]])
        assert len(got) == len(set(got))
        assert set(got) == want


def test_particles_left_dry_are_neither_rows_nor_a_rows_neighbours():
    """The grid lists no neighbours for the particles it leaves unmarked (NeighbourGrid.wet), and
    the pressure pass skips them. On the gradual dam break, whose tank walls stand well above the
    water, that is most of the wall. By brute force at the list's positions: none of them has fluid
    within the cutoff, nor has any particle within the cutoff of it, and none is a PPE row."""
    from taichi_mps import load_case
    from taichi_mps.core.solver import MPSSolver
    s = MPSSolver(load_case("cases/gradual_dam_2d.toml", {"domain.l0": 0.008}))
    for _ in range(3):
        s.step()
    kind, act = s.kind.to_numpy(), s.active.to_numpy() == 1
    wet = s.grid.wet.to_numpy() == 1
    x = s.grid.x_ref.to_numpy()
    d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(-1)
    near = (d2 < s.grid.cutoff ** 2) & act[None, :] & act[:, None]
    np.fill_diagonal(near, False)
    has_fluid = (near & (kind == 0)[None, :]).any(1)
    dry = act & ~wet & (kind == 1)
    assert dry.sum() > 0.4 * (kind == 1).sum()          # the walls above the water
    assert np.all(wet[act & (kind == 0)])
    assert not has_fluid[dry].any()
    assert not (near[dry] & has_fluid[None, :]).any()
    assert np.all(s.grid.count.to_numpy()[~wet] == 0)
    assert np.all(s.row_of.to_numpy()[dry] < 0)


def test_neighbour_overflow_is_counted():
    x = np.zeros((20, 2)) + 0.05
    x[:, 0] += np.arange(20) * 1e-4
    g = NeighbourGrid(2, 20, [0, 0], [0.1, 0.1], 0.01, 8, ti.f64, serial=True)
    xf = ti.Vector.field(2, ti.f64, 20)
    kf = ti.field(ti.i32, 20)
    af = ti.field(ti.i32, 20)
    xf.from_numpy(x)
    af.fill(1)
    g.build(xf, af, kf)
    assert g.overflow[None] == 20 and g.max_count[None] == 19


def random_spd(n, rng, k=6):
    """A graph-Laplacian-like SPD matrix: negative off-diagonals, diagonally dominant, some
    rows strictly (as rows next to Dirichlet particles are)."""
    A = np.zeros((n, n))
    for i in range(n):
        for j in rng.choice(n, size=k, replace=False):
            if j != i:
                w = rng.random() + 0.1
                A[i, j] -= w
                A[j, i] -= w
    diag = -A.sum(axis=1)
    diag[rng.random(n) < 0.1] += rng.random() + 0.5
    A[np.diag_indices(n)] = diag
    return A


def load_dense(solver, A):
    rows = [[(j, A[i, j]) for j in np.nonzero(A[i])[0] if j != i] for i in range(A.shape[0])]
    solver.set_rows(rows, np.diag(A).copy())


@pytest.mark.parametrize("serial,pre", [(True, "jacobi"), (False, "jacobi"), (True, "ssor"), (True, "dilu")])
def test_pcg_equals_dense_solve(serial, pre):
    rng = np.random.default_rng(7)
    n, cap = 300, 40
    A = random_spd(n, rng)
    b = rng.standard_normal(n)
    solver = PCG(n, cap, ti.f64, serial, tol=1e-13, max_iter=5000, check_every=3, preconditioner=pre)
    load_dense(solver, A)
    solver.b.from_numpy(b)
    solver.x.fill(0.0)
    it, res, ok = solver.solve()
    x = solver.x.to_numpy()
    ref = np.linalg.solve(A, b)
    # the residual the solver reports is the true one: recompute it from x
    true_res = np.linalg.norm(b - A @ x) / np.linalg.norm(b)
    assert ok and res <= 1e-13 and it > 5
    assert abs(true_res - res) <= 1e-14
    assert np.linalg.norm(x - ref) / np.linalg.norm(ref) < 1e-10
    # warm start from the solution: converged at once
    it2, _, ok2 = solver.solve()
    assert ok2 and it2 <= 1


def test_ssor_needs_fewer_iterations_than_jacobi_on_a_lattice_laplacian():
    """On the 5-point Laplacian of a 40 x 40 grid with a Dirichlet edge, in lexicographic order,
    SSOR (omega 1.6) must need well under half of Jacobi's iterations (theory: O(h^-1/2) against
    O(h^-1)); a wrong Eisenstat transform converges slowly or not at all."""
    k = 40
    n = k * k
    A = np.zeros((n, n))
    for i in range(k):
        for j in range(k):
            r = i * k + j
            A[r, r] = 4.0
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                if 0 <= i + di < k and 0 <= j + dj < k:
                    A[r, (i + di) * k + j + dj] = -1.0
    b = np.ones(n)
    its = {}
    for pre in ("jacobi", "ssor"):
        solver = PCG(n, 8, ti.f64, True, tol=1e-8, max_iter=5000, check_every=1, preconditioner=pre)
        load_dense(solver, A)
        solver.b.from_numpy(b)
        solver.x.fill(0.0)
        it, res, ok = solver.solve()
        assert ok
        assert np.allclose(solver.x.to_numpy(), np.linalg.solve(A, b), rtol=1e-6)
        its[pre] = it
    assert its["ssor"] < 0.5 * its["jacobi"], its


@pytest.mark.parametrize("alpha", [0.0, 0.5, 1.0])
def test_dilu_pivots_keep_the_diagonal_or_the_row_sums(alpha):
    """The D-ILU preconditioner M = (D~ + L) D~^-1 (D~ + U), built densely from the pivots the solver
    computed: the pivots follow the recurrence D~_i = a_ii - sum_{j<i} a_ij (alpha s_j + (1 - alpha) a_ji)
    / D~_j (s_j: row j's sum right of the diagonal), so that with alpha = 0 M has A's diagonal and with
    alpha = 1 A's row sums; M is symmetric positive definite. Exact up to round-off (1e-12 of the
    entries)."""
    rng = np.random.default_rng(3)
    n = 120
    A = random_spd(n, rng)
    solver = PCG(n, 40, ti.f64, True, tol=1e-12, max_iter=500, preconditioner="dilu", ilu_alpha=alpha)
    load_dense(solver, A)
    solver.b.from_numpy(rng.standard_normal(n))
    solver.x.fill(0.0)
    it, res, ok = solver.solve()
    assert ok
    got = solver.dtil.to_numpy()[:n]
    want = np.zeros(n)
    for i in range(n):
        acc = sum(A[i, j] * (alpha * A[j, j + 1:].sum() + (1 - alpha) * A[j, i]) / want[j] for j in range(i) if A[i, j])
        want[i] = A[i, i] - acc
    assert np.allclose(got, want, rtol=1e-12, atol=0)
    L, U = np.tril(A, -1), np.triu(A, 1)
    M = (np.diag(got) + L) @ np.diag(1 / got) @ (np.diag(got) + U)
    scale = np.abs(A).max()
    if alpha == 0.0:
        assert np.allclose(np.diag(M), np.diag(A), rtol=0, atol=1e-12 * scale)
    if alpha == 1.0:
        assert np.allclose(M.sum(1), A.sum(1), rtol=0, atol=1e-12 * scale * n)
    assert np.allclose(M, M.T, atol=1e-12 * scale) and np.linalg.eigvalsh(M).min() > 0


def lattice_laplacian_rows(k):
    """The 5-point Laplacian on a k x k grid with a Dirichlet edge, rows in lexicographic order."""
    rows = []
    for i in range(k):
        for j in range(k):
            rows.append([((i + di) * k + j + dj, -1.0) for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))
                         if 0 <= i + di < k and 0 <= j + dj < k])
    return rows, np.full(k * k, 4.0)


def test_modified_ilu_iterations_grow_as_the_square_root_of_the_resolution():
    """CG iterations on the 5-point Laplacian from a 32 x 32 to a 128 x 128 grid (tol 1e-10, b = 1).
    Modified ILU's condition number grows as h^-1, so its iterations about double over the fourfold
    refinement; SSOR at a fixed omega = 1.6 (the solver's) tends to h^-2, fourfold, once h is small
    against 2 - omega. The bars: modified ILU grows at most 2.5x and needs fewer iterations than SSOR
    on the finer grid."""
    its = {}
    for pre in ("ssor", "dilu"):
        for k in (32, 128):
            rows, diag = lattice_laplacian_rows(k)
            solver = PCG(k * k, 4, ti.f64, True, tol=1e-10, max_iter=5000, check_every=1, preconditioner=pre,
                         ilu_alpha=1.0)
            solver.set_rows(rows, diag)
            solver.b.from_numpy(np.ones(k * k))
            solver.x.fill(0.0)
            it, res, ok = solver.solve()
            assert ok
            its[pre, k] = it
    assert its["dilu", 128] <= 2.5 * its["dilu", 32], its
    assert its["dilu", 128] < its["ssor", 128], its
    assert its["ssor", 128] / its["ssor", 32] > its["dilu", 128] / its["dilu", 32], its


@pytest.mark.parametrize("pre", ["ssor", "dilu"])
def test_pcg_rejects_ssor_in_parallel_mode(pre):
    with pytest.raises(ValueError, match="serial"):
        PCG(4, 2, ti.f64, False, tol=1e-8, max_iter=10, preconditioner=pre)


def test_pcg_zero_rhs_gives_zero():
    for pre in ("jacobi", "ssor", "dilu"):
        solver = PCG(4, 2, ti.f64, True, tol=1e-8, max_iter=10, preconditioner=pre)
        solver.set_rows([[], [], [], []], np.full(4, 2.0))
        solver.b.fill(0.0)
        solver.x.fill(5.0)
        it, res, ok = solver.solve()
        assert ok and it == 0 and np.all(solver.x.to_numpy() == 0.0)


@pytest.mark.parametrize("model", [{}, {"model__re_lap": 3.1}, {"model__re_grad": 2.6},
                                   {"model__gradient_weight": "paper"}])
def test_reused_neighbour_list_holds_every_pair_the_sums_use(model):
    """The list holds the pairs within the grid's cutoff at its build and is reused while no
    particle has moved half the skin, so a pair may have come closer by the whole skin since:
    cutoff - skin must cover every radius a pair sum uses (re_n, re_lap and the 'sqrt' gradient's
    re_grad). With re_lap = 2.1 < re_grad = 2.3, a cutoff from re_n and re_lap alone would miss
    pairs at 2.1-2.3 l0, among them the sqrt(5) l0 pairs that hold the surface row."""
    from helpers import block_case
    from taichi_mps.core.solver import MPSSolver
    s = MPSSolver(block_case((0.0, 0.0), (0.05, 0.05), l0=0.01, **model))
    radii = [s.const.re_n, s.const.re_lap] + ([s.const.re_grad] if s.const.grad_sqrt else [])
    assert s.grid.cutoff - 2 * s.half_skin >= max(radii) - 1e-12


# ---------------------------------------------------------------------- the multigrid preconditioner
CELL = 2.5      # lattice spacings per cell of the tests' multigrid (the PPE's is re + skin = 2.8 l0)


@functools.lru_cache(maxsize=None)
def lattice_rows(k):
    """A k x k lattice operator like the PPE's: 8 neighbours (weights 1 and 0.3), rows by height
    then x, and a Dirichlet row above the top (its weights stay on the diagonal). Returns the rows,
    the diagonal, each row's cell coordinates and the dense matrix (None above 4 096 rows)."""
    rows, diag, cells = [], [], []
    for j in range(k):
        for i in range(k):
            e, d = [], 0.0
            for di, dj, w in ((1, 0, 1.0), (-1, 0, 1.0), (0, 1, 1.0), (0, -1, 1.0),
                              (1, 1, 0.3), (-1, 1, 0.3), (1, -1, 0.3), (-1, -1, 0.3)):
                ii, jj = i + di, j + dj
                if 0 <= ii < k and 0 <= jj < k:
                    e.append(((jj * k + ii), -w))
                    d += w
                elif jj == k:
                    d += w
            rows.append(e)
            diag.append(d)
            cells.append((int(i // CELL), int(j // CELL)))
    A = None
    if k * k <= 4096:
        A = np.diag(diag)
        for r, e in enumerate(rows):
            for c, v in e:
                A[r, c] = v
    return rows, np.array(diag), np.array(cells), A


def mg_solver(k_max, tol=1e-10):
    dims = (int(np.ceil(k_max / CELL)),) * 2
    return PCG(k_max * k_max, 8, ti.f64, True, tol=tol, max_iter=5000, preconditioner="mg", cells=(2, dims))


def colour_numbered(rows, diag, cells, dims):
    """The same matrix with its rows renumbered in the multigrid's colour order (as the PPE
    assembly numbers them); returns it and the permutation (new row -> old row)."""
    from taichi_mps.core.multigrid import row_order
    perm = row_order(cells, dims)
    new_of = np.empty_like(perm)
    new_of[perm] = np.arange(len(perm))
    rows2 = [[(int(new_of[c]), v) for c, v in rows[o]] for o in perm]
    return rows2, np.asarray(diag)[perm], np.asarray(cells)[perm], perm


def load_lattice(solver, k, b):
    """Load the k x k lattice and right-hand side b (in the lattice's own order); the multigrid's
    rows are numbered in its colour order. Returns the dense matrix and the permutation (None
    where the rows keep the lattice's order)."""
    rows, diag, cells, A = lattice_rows(k)
    perm = None
    if solver.mg is not None:
        rows, diag, cells, perm = colour_numbered(rows, diag, cells, solver.mg.levels[0])
        b = np.asarray(b)[perm]
    solver.set_rows(rows, diag)
    if solver.mg is not None:
        solver.mg.set_cells(cells)
    full = np.zeros(solver.n_max)
    full[:len(b)] = b
    solver.b.from_numpy(full)
    solver.x.fill(0.0)
    return A, perm


def solution(solver, perm, n):
    """x in the lattice's own order."""
    x = solver.x.to_numpy()[:n]
    if perm is None:
        return x
    out = np.empty(n)
    out[perm] = x
    return out


def test_multigrid_cycle_schedule_visits_each_level_as_a_w_then_v_cycle():
    """Level l is visited 2^min(l, w) times (W-cycle on the w finest levels, V below), every visit
    but the coarsest's is a forward sweep, a restriction, the coarser visits, a prolongation and a
    backward sweep, and the whole cycle is a palindrome of its sweeps (what makes M symmetric)."""
    from taichi_mps.core.multigrid import COARSE, POST, PRE, cycle_schedule, level_dims
    assert level_dims((20, 9)) == [(20, 9), (10, 5), (5, 3), (3, 2)]
    ops = cycle_schedule(5, "W", w_levels=2)
    for lev in range(5):
        assert sum(1 for o in ops if o == (PRE, lev)) == 2 ** min(lev, 2)
        assert sum(1 for o in ops if o == (POST, lev)) == 2 ** min(lev, 2)
    assert sum(1 for o in ops if o == (COARSE, 5)) == 4
    sweeps = [(0 if o[0] == PRE else 1, o[1]) for o in ops if o[0] in (PRE, POST)]
    assert [lev for _, lev in sweeps] == [lev for _, lev in reversed(sweeps)]
    assert cycle_schedule(3, "V") == [(PRE, 0), (1, 0), (PRE, 1), (1, 1), (PRE, 2), (1, 2), (COARSE, 3),
                                      (3, 2), (POST, 2), (3, 1), (POST, 1), (3, 0), (POST, 0)]


def test_multigrid_preconditioner_is_symmetric_positive_definite():
    """CG needs M symmetric positive definite: M applied to every unit vector of a 12 x 12 lattice
    (144 rows, four levels) gives a matrix symmetric to round-off (1e-12 of its largest entry) with
    all eigenvalues positive, and M A has eigenvalues within (0, 2): the cycle reduces every error."""
    k = 12
    solver = mg_solver(k)
    A, perm = load_lattice(solver, k, np.zeros(k * k))
    A = A[np.ix_(perm, perm)]           # the matrix as the multigrid numbers its rows
    n = k * k
    M = np.zeros((n, n))
    for c in range(n):
        e = np.zeros(solver.n_max)
        e[c] = 1.0
        solver.r.from_numpy(e)
        solver._apply_mg()
        M[:, c] = solver.z.to_numpy()[:n]
    assert solver.mg.n_levels >= 3
    assert np.abs(M - M.T).max() <= 1e-12 * np.abs(M).max()
    assert np.linalg.eigvalsh(0.5 * (M + M.T)).min() > 0.0
    ev = np.linalg.eigvals(M @ A).real
    assert ev.min() > 0.0 and ev.max() < 2.0, (ev.min(), ev.max())


def test_multigrid_pcg_equals_dense_solve_and_its_iterations_stay_flat():
    """The multigrid PCG solves a 40 x 40 lattice to the dense solution (relative error 1e-8 at a
    residual tolerance of 1e-10, this operator's condition number being about 1e3). From 32 x 32
    to 128 x 128 (16 times the rows) its iteration count may grow by at most 1.5 times, where
    SSOR's (lexicographic order, omega 1.6) grows by more than 2.5 times: the grid-independence
    that is the preconditioner's point (measured 21 -> 32 in the multicolour order, and 40 -> 128)."""
    rng = np.random.default_rng(3)
    solver = mg_solver(128)
    A, perm = load_lattice(solver, 40, b := rng.standard_normal(1600))
    it, res, ok = solver.solve()
    x = solution(solver, perm, 1600)
    assert ok and res <= 1e-10
    assert np.linalg.norm(x - np.linalg.solve(A, b)) / np.linalg.norm(x) < 1e-8
    its = {}
    for pre in ("mg", "ssor"):
        s = solver if pre == "mg" else PCG(128 * 128, 8, ti.f64, True, tol=1e-10, max_iter=5000,
                                           preconditioner="ssor")
        for k in (32, 128):
            load_lattice(s, k, rng.standard_normal(k * k))
            it, res, ok = s.solve()
            assert ok
            its[pre, k] = it
    assert its["mg", 128] <= 1.5 * its["mg", 32], its
    assert its["ssor", 128] > 2.5 * its["ssor", 32], its
    assert its["mg", 128] < 0.3 * its["ssor", 128], its


def test_pcg_rejects_multigrid_without_its_cells_and_ssor_in_parallel_mode():
    with pytest.raises(ValueError, match="cell grid"):
        PCG(4, 2, ti.f64, True, tol=1e-8, max_iter=10, preconditioner="mg")
    with pytest.raises(ValueError, match="serial"):
        PCG(4, 2, ti.f64, False, tol=1e-8, max_iter=10, preconditioner="ssor")


def test_multigrid_rejects_rows_out_of_its_colour_order():
    solver = mg_solver(8)
    rows, diag, cells, _ = lattice_rows(8)
    solver.set_rows(rows, diag)
    with pytest.raises(ValueError, match="colour order"):
        solver.mg.set_cells(cells)       # the lattice's own order: by height, then x


def test_colour_order_puts_no_two_neighbouring_cells_in_one_colour():
    """The multicolour sweep's premise: cells of one colour are never neighbours (their coordinates
    differ by 2 or more along some axis, or they are the same cell), in 2D and 3D."""
    from taichi_mps.core.multigrid import colour_order
    for dims in ((5, 4), (3, 4, 5)):
        order, starts = colour_order(dims)
        assert sorted(order.tolist()) == list(range(int(np.prod(dims))))
        assert starts[0] == 0 and starts[-1] == np.prod(dims) and len(starts) == 2 ** len(dims) + 1
        v = np.array(np.unravel_index(order, dims)).T
        for k in range(2 ** len(dims)):
            block = v[starts[k]:starts[k + 1]]
            d = np.abs(block[:, None, :] - block[None, :, :]).max(axis=2)
            assert not ((d == 1)).any()


def test_multigrid_pcg_gives_the_same_bits_in_parallel_and_serial_mode():
    """Rows numbered in colour order make the multicolour sweeps the sequential Gauss-Seidel, and
    every sum is taken in a fixed order, so the parallel mode (one loop per colour, level 1 swept in
    parallel too) reproduces the serial solve exactly: the same iterations and the same x, bit for
    bit, on a 40 x 40 lattice."""
    rng = np.random.default_rng(11)
    b = rng.standard_normal(1600)
    got = {}
    for serial in (True, False):
        s = PCG(1600, 8, ti.f64, serial, tol=1e-10, max_iter=500, preconditioner="mg",
                cells=(2, (16, 16)), mg_options=dict(serial_below=64))
        assert s.mg.split == 2              # level 1 (256 cells) in the kernel's own loops
        A, perm = load_lattice(s, 40, b)
        it, res, ok = s.solve()
        assert ok
        got[serial] = it, solution(s, perm, 1600)
        if not serial:
            # the first solve reads the stop flag after every launch (no count of its slot yet); the
            # same solve again queues a first batch of the last count less two, here set 5 launches
            # past the stop: those launches do nothing, and one read ends the solve
            assert s.flag_reads == it
            s.x.fill(0.0)
            s.last_iters[0] = it + 7
            assert s.solve()[0] == it and s.flag_reads == 1
            assert np.array_equal(solution(s, perm, 1600), got[False][1])
    assert got[True][0] == got[False][0]
    assert np.array_equal(got[True][1], got[False][1])
    assert np.linalg.norm(got[True][1] - np.linalg.solve(A, b)) / np.linalg.norm(got[True][1]) < 1e-8


def test_multigrid_pcg_equals_dense_solve_in_3d():
    """The 3D stencils (27 offsets, 2 x 2 x 2 merging): a 10 x 10 x 10 lattice with 6 neighbours and
    a Dirichlet layer above the top, cells of 2.5 spacings (two coarse levels), solved to a relative
    residual of 1e-10, equals the dense solution to 1e-8."""
    k = 10
    idx = lambda i, j, l: (j * k + l) * k + i
    rows, diag, cells = [], [], []
    for j in range(k):
        for l in range(k):
            for i in range(k):
                e, d = [], 0.0
                for di, dj, dl in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)):
                    ii, jj, ll = i + di, j + dj, l + dl
                    if 0 <= ii < k and 0 <= jj < k and 0 <= ll < k:
                        e.append((idx(ii, jj, ll), -1.0))
                        d += 1.0
                    elif jj == k:
                        d += 1.0
                rows.append(e)
                diag.append(d)
                cells.append((int(i // CELL), int(j // CELL), int(l // CELL)))
    n = k ** 3
    A = np.diag(diag)
    for r, e in enumerate(rows):
        for c, v in e:
            A[r, c] = v
    dims = (int(np.ceil(k / CELL)),) * 3
    solver = PCG(n, 6, ti.f64, True, tol=1e-10, max_iter=500, preconditioner="mg", cells=(3, dims))
    rows, diag, cells, perm = colour_numbered(rows, diag, cells, dims)
    solver.set_rows(rows, diag)
    solver.mg.set_cells(cells)
    b = np.random.default_rng(5).standard_normal(n)
    solver.b.from_numpy(b[perm])
    solver.x.fill(0.0)
    it, res, ok = solver.solve()
    x = solution(solver, perm, n)
    assert ok and solver.mg.n_levels >= 2
    assert np.linalg.norm(x - np.linalg.solve(A, b)) / np.linalg.norm(x) < 1e-8

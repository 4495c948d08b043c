"""Binning against brute force; the PCG against a dense solve."""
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
    active = (rng.random(n) > 0.1).astype(np.int32)
    cutoff = 0.012
    g = NeighbourGrid(dim, n, [0.0] * dim, [0.1] * dim, cutoff, 256, ti.f64, serial=True)
    xf = ti.Vector.field(dim, ti.f64, n)
    kf = ti.field(ti.i32, n)
    af = ti.field(ti.i32, n)
    xf.from_numpy(x)
    kf.from_numpy(kind)
    af.from_numpy(active)
    g.build(xf, af, kf)
    assert g.overflow[None] == 0
    cnt = g.count.to_numpy()
    nbr = g.nbr.to_numpy()
    d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(-1)
    for i in range(n):
        if not active[i] or kind[i] == 2:
            assert cnt[i] == 0
            continue
        want = set(np.nonzero((d2[i] < cutoff ** 2) & (active == 1))[0]) - {i}
        got = list(nbr[i, :cnt[i]])
        assert len(got) == len(set(got))
        assert set(got) == want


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


@pytest.mark.parametrize("serial,pre", [(True, "jacobi"), (False, "jacobi"), (True, "ssor")])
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


def test_pcg_rejects_ssor_in_parallel_mode():
    with pytest.raises(ValueError, match="serial"):
        PCG(4, 2, ti.f64, False, tol=1e-8, max_iter=10, preconditioner="ssor")


def test_pcg_zero_rhs_gives_zero():
    for pre in ("jacobi", "ssor"):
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

"""Binning against brute force; the PCG against a dense solve."""
import numpy as np
import pytest
import taichi as ti

from taichi_mps.grid import NeighbourGrid
from taichi_mps.pcg import PCG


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


@pytest.mark.parametrize("serial", [True, False])
def test_pcg_equals_dense_solve(serial):
    rng = np.random.default_rng(7)
    n, cap = 300, 40
    A = random_spd(n, rng)
    b = rng.standard_normal(n)
    solver = PCG(n, cap, ti.f64, serial, tol=1e-13, max_iter=5000, check_every=3)
    col = np.zeros((n, cap), np.int32)
    val = np.zeros((n, cap))
    nnz = np.zeros(n, np.int32)
    for i in range(n):
        js = [j for j in np.nonzero(A[i])[0] if j != i]
        nnz[i] = len(js)
        col[i, :len(js)] = js
        val[i, :len(js)] = A[i, js]
    solver.col.from_numpy(col)
    solver.val.from_numpy(val)
    solver.nnz.from_numpy(nnz)
    solver.diag.from_numpy(np.diag(A).copy())
    solver.b.from_numpy(b)
    solver.x.fill(0.0)
    solver.nrows[None] = n
    it, res, ok = solver.solve()
    x = solver.x.to_numpy()
    ref = np.linalg.solve(A, b)
    assert ok and res <= 1e-13 and it > 5
    assert np.linalg.norm(x - ref) / np.linalg.norm(ref) < 1e-10
    # warm start from the solution: converged at once
    it2, _, ok2 = solver.solve()
    assert ok2 and it2 <= 1


def test_pcg_zero_rhs_gives_zero():
    solver = PCG(4, 2, ti.f64, True, tol=1e-8, max_iter=10)
    solver.diag.fill(2.0)
    solver.b.fill(0.0)
    solver.x.fill(5.0)
    solver.nrows[None] = 4
    it, res, ok = solver.solve()
    assert ok and it == 0 and np.all(solver.x.to_numpy() == 0.0)

"""MPS kernel and the lattice constants n0 and lambda0 (paper eqs. 3, 5, 6).

The per-pair Taichi functions live here too so that every operator shares one kernel
definition. The neighbour sums themselves are in :mod:`taichi_mps.core.solver`.
"""

import itertools
import math

import numpy as np
import taichi as ti


def weight(r, re):
    """Kernel, eq. (3): W(r) = re / (0.85 r + 0.15 re) - 1 for 0 <= r < re, else 0 (numpy)."""
    r = np.asarray(r, dtype=float)
    return np.where(r < re, re / (0.85 * r + 0.15 * re) - 1.0, 0.0)


@ti.func
def w_ti(r, re):
    """Kernel, eq. (3), inside Taichi code."""
    w = 0.0
    if r < re:
        w = re / (0.85 * r + 0.15 * re) - 1.0
    return w


def lattice_offsets(dim: int, re: float, l0: float = 1.0) -> np.ndarray:
    """Offsets r_j - r_i of a full square lattice of spacing l0 within re, j != i."""
    m = int(math.ceil(re / l0)) + 1
    pts = []
    for idx in itertools.product(range(-m, m + 1), repeat=dim):
        if any(idx):
            v = np.array(idx, dtype=float) * l0
            if np.linalg.norm(v) < re:
                pts.append(v)
    return np.array(pts)


def n0_lattice(dim: int, re: float, l0: float = 1.0) -> float:
    """Reference number density n0 = sum_j W(|r_j - r_i|) over a perfect lattice."""
    d = np.linalg.norm(lattice_offsets(dim, re, l0), axis=1)
    return float(weight(d, re).sum())


def lambda0_lattice(dim: int, re: float, l0: float = 1.0) -> float:
    """Laplacian constant, eq. (6): lambda = sum W r^2 / sum W over a perfect lattice."""
    d = np.linalg.norm(lattice_offsets(dim, re, l0), axis=1)
    w = weight(d, re)
    return float((w * d * d).sum() / w.sum())


def max_lattice_neighbours(dim: int, radius: float, l0: float = 1.0) -> int:
    return len(lattice_offsets(dim, radius, l0))


def gradient_weight(kind: str, r, re):
    """Pair weight g(r) of the gradient <grad P>_i = C sum_j (P_j + P_i) r_ij g(r_ij) (numpy):
    'paper' g = W(r)/r^2 (eq. 4); 'sqrt' g = sqrt(re/r - 1)/r, both zero beyond re."""
    r = np.asarray(r, dtype=float)
    if kind == "paper":
        return weight(r, re) / (r * r)
    if kind == "sqrt":
        return np.where(r < re, np.sqrt(np.maximum(re / r - 1.0, 0.0)) / r, 0.0)
    raise ValueError(kind)


def gradient_constant(dim: int, kind: str, re: float, l0: float = 1.0) -> float:
    """C such that C sum_j (r_j . a) r_j g(r_j) = a over a full lattice: the gradient of a linear
    field is exact. For 'paper' this is D / n0 (the paper's constant)."""
    d = lattice_offsets(dim, re, l0)
    r = np.linalg.norm(d, axis=1)
    return float(dim / (r * r * gradient_weight(kind, r, re)).sum())


def lattice_shear_stiffness(dim: int, kind: str, re: float, nk: int | None = None) -> float:
    """Least eigenvalue over the Brillouin zone of the stiffness of a uniformly loaded square
    (2D) or cubic (3D) lattice whose pairs repel with f(r) = C r g(r) (pressure pre-stress, per
    unit 2P/rho): K_ab = -[f'(r) e_a e_b + f(r)/r (delta_ab - e_a e_b)], D(k) = sum_j K_j (1 - cos k.r_j),
    k on an nk^dim grid of [0, pi]^dim (default 17 in 2D, 13 in 3D).
    Negative: some lattice mode (e.g. alternate rows sliding) grows under load."""
    if dim not in (2, 3):
        raise ValueError(f"dim = {dim}: expected 2 or 3")
    nk = nk or (17 if dim == 2 else 13)
    d = lattice_offsets(dim, re, 1.0)
    r = np.linalg.norm(d, axis=1)
    C = gradient_constant(dim, kind, re)
    f = C * r * gradient_weight(kind, r, re)
    h = 1e-6
    fp = C * ((r + h) * gradient_weight(kind, r + h, re) - (r - h) * gradient_weight(kind, r - h, re)) / (2 * h)
    e = d / r[:, None]
    ee = e[:, :, None] * e[:, None, :]
    K = -(fp[:, None, None] * ee + (f / r)[:, None, None] * (np.eye(dim)[None] - ee))
    worst = np.inf
    ks = np.linspace(0, np.pi, nk)
    for k in itertools.product(*([ks] * dim)):
        k = np.array(k)
        if not k.any():
            continue
        Dk = (K * (1 - np.cos(d @ k))[:, None, None]).sum(axis=0)
        worst = min(worst, float(np.linalg.eigvalsh(Dk).min()))
    return worst


def surface_slab_stiffness(kind: str, re: float, nx: int = 20, ny: int = 10, n_fixed: int = 4):
    """Least stiffness of a 2D square-lattice slab of water under a free surface, pressures frozen.

    The slab is nx columns wide (periodic in x) and ny rows deep above n_fixed immobile rows; row m
    below the top carries the hydrostatic pressure P = m (units of rho g l0; the top row is the
    Dirichlet row, P = 0). Pairs repel with the 'sum' gradient's force C (P_i + P_j) r_ij g(r)
    (per unit rho), a central pair force of frozen magnitude, so the stiffness matrix K (the
    negative Jacobian of the accelerations of the mobile particles) is symmetric. Returns
    (least eigenvalue of K in units of g / l0, share of that mode's energy in the top row).
    Negative: a mode under the surface grows even before the pressure responds."""
    C = gradient_constant(2, kind, re)
    xs, ys = np.meshgrid(np.arange(nx, dtype=float), -np.arange(ny + n_fixed, dtype=float))
    X = np.stack([xs.ravel(), ys.ravel()], axis=1)
    P = -X[:, 1]
    d = X[None, :, :] - X[:, None, :]                       # r_j - r_i
    d[..., 0] -= nx * np.round(d[..., 0] / nx)
    r = np.linalg.norm(d, axis=2)
    np.fill_diagonal(r, np.inf)
    near = r < re
    rs = np.where(near, r, 1.0)
    g = np.where(near, gradient_weight(kind, rs, re), 0.0)
    h = 1e-6
    gp = np.where(near, (gradient_weight(kind, rs + h, re) - gradient_weight(kind, np.maximum(rs - h, 1e-9), re))
                  / (2 * h), 0.0)
    w = (P[:, None] + P[None, :]) * C
    # a_i = -sum_j w_ij (r_j - r_i) g(r_ij); d a_i / d r_j = -w_ij [g I + g'/r d d^T]
    e = d / rs[..., None]
    blk = w[..., None, None] * (g[..., None, None] * np.eye(2) + (gp * rs)[..., None, None] * e[..., :, None] * e[..., None, :])
    blk = np.where(near[..., None, None], blk, 0.0)
    # K = -J with J_ij = d a_i / d r_j = -blk_ij (j != i) and J_ii = sum_j blk_ij
    n = len(X)
    Kfull = blk.transpose(0, 2, 1, 3).copy()
    Kfull[np.arange(n), :, np.arange(n), :] -= blk.sum(axis=1)
    mob = np.nonzero(X[:, 1] > -ny)[0]
    K = Kfull[mob][:, :, mob].reshape(2 * len(mob), 2 * len(mob))
    vals, vecs = np.linalg.eigh(K)          # symmetric: frozen central pair forces are conservative
    amp = (vecs[:, 0].reshape(-1, 2) ** 2).sum(axis=1)
    top = X[mob, 1] == 0
    return float(vals[0]), float(amp[top].sum() / amp.sum())

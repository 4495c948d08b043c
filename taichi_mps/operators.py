"""MPS kernel and the lattice constants n0 and lambda0 (paper eqs. 3, 5, 6; SPEC §2).

The per-pair Taichi functions live here too so that every operator shares one kernel
definition. The neighbour sums themselves are in :mod:`taichi_mps.solver`.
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

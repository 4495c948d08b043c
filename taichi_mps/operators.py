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

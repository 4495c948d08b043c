"""Initial particles from the case's blocks.

Tank: inner box [0, L] x [0, H] (x [0, W] in 3D), open top; its walls are `wall_layers` WALL
layers facing the fluid with `dummy_layers` DUMMY layers behind. Water blocks are filled with
FLUID particles at the centres of an l0 lattice. The dam is a plate of `thickness_layers`
columns standing on the floor; both faces are WALL layers, the inside DUMMY.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from taichi_mps.case import Case
from taichi_mps.core.kinds import DUMMY, FLUID, WALL


@dataclass
class Particles:
    x: np.ndarray        # (N, D) positions
    kind: np.ndarray     # (N,) FLUID / WALL / DUMMY
    is_dam: np.ndarray   # (N,) bool, particles of the moving dam plate

    @property
    def n(self) -> int:
        return len(self.kind)

    def count(self, kind) -> int:
        return int((self.kind == kind).sum())


def _centres(lo: float, hi: float, l0: float) -> np.ndarray:
    """Lattice cell centres (i + 1/2) l0 in [lo, hi] (l0-aligned, tolerant to round-off)."""
    i0 = int(np.floor(lo / l0 + 1e-9))
    i1 = int(np.ceil(hi / l0 - 1e-9))
    return (np.arange(i0, i1) + 0.5) * l0


def tank_particles(case: Case):
    d = case.domain
    l0, D = d.l0, d.dim
    nl = d.wall_layers + d.dummy_layers
    lo, hi = case.tank_box()
    axes = []
    for a in range(D):
        top = hi[a] if a == 1 else hi[a] + nl * l0      # open top: walls end at tank_height
        axes.append(_centres(lo[a] - nl * l0, top, l0))
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, D)
    depth = np.zeros(len(grid))
    for a in range(D):
        below = lo[a] - grid[:, a]
        above = grid[:, a] - hi[a] if a != 1 else np.full(len(grid), -1.0)
        depth = np.maximum(depth, np.maximum(below, above))
    layer = np.ceil(depth / l0 - 1e-9)           # 0 inside the tank, 1.. outside
    keep = layer >= 1
    grid, layer = grid[keep], layer[keep]
    kind = np.where(layer <= d.wall_layers, WALL, DUMMY).astype(np.int32)
    return grid, kind


def _block_axes(w, l0, D):
    """The lattice coordinates of a water block along each axis."""
    return [_centres(w.min[a], w.max[a], l0) for a in range(D)]


def water_particles(case: Case):
    l0, D = case.domain.l0, case.domain.dim
    blocks = []
    for k, w in enumerate(case.water):
        axes = _block_axes(w, l0, D)
        pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, D)
        if w.jitter > 0:
            rng = np.random.default_rng([w.seed, k])
            pts = pts + rng.uniform(-w.jitter * l0, w.jitter * l0, size=pts.shape)
        blocks.append(pts)
    return np.concatenate(blocks)


def hydrostatic_pressure(case: Case, x: np.ndarray, kind: np.ndarray) -> np.ndarray:
    """The pressure of the water at rest, rho g (top - y), top its block's surface (water.max[1]): for each
    fluid particle from its own block (in the order of water_particles), for a wall particle from the blocks
    within max(re_n, re_lap) of it (the largest), 0 elsewhere."""
    d, fl = case.domain, case.fluid
    l0, D = d.l0, d.dim
    reach = max(case.model.re_n, case.model.re_lap) * l0
    rg = fl.rho * fl.gravity
    p = np.zeros(len(kind))
    k0 = 0
    for w in case.water:
        nb = int(np.prod([len(c) for c in _block_axes(w, l0, D)]))
        p[k0:k0 + nb] = rg * np.maximum(w.max[1] - x[k0:k0 + nb, 1], 0.0)
        k0 += nb
        near = kind == WALL
        for a in range(D):
            near &= (x[:, a] >= w.min[a] - reach) & (x[:, a] <= w.max[a] + reach)
        p[near] = np.maximum(p[near], rg * np.maximum(w.max[1] - x[near, 1], 0.0))
    return p


def dam_particles(case: Case):
    d, dm = case.domain, case.dam
    l0, D = d.l0, d.dim
    nx = dm.thickness_layers
    xs = dm.x + (np.arange(nx) + 0.5) * l0
    # the plate reaches down through the floor's layers, and the floor under it is left out:
    # as the plate sinks, its upper part takes the floor's place, so no particle ever
    # overlaps another and none vanishes next to the fluid
    ys = _centres(-case.wall_thickness, dm.height, l0)
    axes = [xs, ys] + ([_centres(0.0, d.tank_width, l0)] if D == 3 else [])
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, D)
    col = np.rint((pts[:, 0] - dm.x) / l0 - 0.5).astype(int)
    face = np.minimum(col, nx - 1 - col)         # 0 on either face
    kind = np.where(face < d.wall_layers, WALL, DUMMY).astype(np.int32)
    return pts, kind


def wall_normals(case: Case, parts: Particles) -> np.ndarray:
    """The inward unit normal of every WALL particle (zero for the others), (N, D).

    A tank wall particle's normal points from it to the nearest point of the inner box [0, L] x [0, H]
    (x [0, W]), the top left open: along an axis on a face, the diagonal at an edge or corner. A dam
    particle's points out of the plate through its nearest face (upstream, downstream or crest; the
    sum of the nearest at an edge), at its place at t = 0; the step gives +y to one that has sunk
    below the floor (it stands in for the floor there)."""
    d = case.domain
    D, l0 = d.dim, d.l0
    x = parts.x.astype(np.float64)
    lo, hi = (np.asarray(b, float) for b in case.tank_box())
    inner = np.clip(x, lo, np.where(np.arange(D) == 1, np.inf, hi))
    n = inner - x
    if case.dam is not None:
        dm = parts.is_dam
        x0, x1 = case.dam.x, case.dam_face_x
        depth = np.stack([x[dm, 0] - x0, x1 - x[dm, 0], case.dam.height - x[dm, 1]], axis=1)
        faces = np.zeros((3, D))
        faces[0, 0], faces[1, 0], faces[2, 1] = -1.0, 1.0, 1.0
        nearest = depth <= depth.min(axis=1, keepdims=True) + 1e-9 * l0
        n[dm] = nearest.astype(float) @ faces
    norm = np.linalg.norm(n, axis=1)
    wall = (parts.kind == WALL) & (norm > 0)
    out = np.zeros_like(x)
    out[wall] = n[wall] / norm[wall, None]
    return out


def build_particles(case: Case) -> Particles:
    """All particles of the scene: fluid first, then tank walls, then the dam."""
    xf = water_particles(case)
    xt, kt = tank_particles(case)
    parts_x = [xf, xt]
    parts_k = [np.full(len(xf), FLUID, np.int32), kt]
    parts_d = [np.zeros(len(xf), bool), np.zeros(len(xt), bool)]
    if case.dam is not None:
        xd, kd = dam_particles(case)
        x1 = case.dam_face_x
        under = (xt[:, 0] > case.dam.x) & (xt[:, 0] < x1) & (xt[:, 1] < 0)
        if case.domain.dim == 3:
            # only under the plate itself: the side walls' layers below the floor stay, or
            # water at the plate's foot runs out through the gap between plate and side wall
            under &= (xt[:, 2] > 0.0) & (xt[:, 2] < case.domain.tank_width)
        xt, kt = xt[~under], kt[~under]
        parts_x[1], parts_k[1] = xt, kt
        parts_d[1] = np.zeros(len(xt), bool)
        parts_x.append(xd)
        parts_k.append(kd)
        parts_d.append(np.ones(len(xd), bool))
    return Particles(np.concatenate(parts_x), np.concatenate(parts_k), np.concatenate(parts_d))

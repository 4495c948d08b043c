"""Uniform-grid binning by a stable counting sort, and the per-step neighbour list (docs/model.md, The equations, step 1).

With serial loops the sort is one sequential pass. With parallel loops (GPUs, large scenes) it has
no serial loop over particles: a blocked prefix sum over the cells, a scatter by atomic slots, and
each cell's few particles then sorted by index, which gives the serial pass's order exactly."""

import math

import numpy as np
import taichi as ti

from taichi_mps.core.kinds import DUMMY, FLUID

SCAN_BLOCK = 256        # cells per block of the parallel prefix sum


@ti.data_oriented
class NeighbourGrid:
    """Bins active particles into cells of size >= cutoff and lists, for every active non-dummy
    particle near fluid (``wet``, below), all active particles within ``cutoff`` (radius + skin), in
    cell order then index order: the list is the same on every run and every thread count. It
    keeps the positions it was built at (``x_ref``) and the number of active particles then, so
    the caller can reuse the list while no particle has moved more than half the skin (a Verlet
    list).

    Overflow of the per-particle capacity is counted in ``overflow`` and reported by the caller.

    ``wet[i]`` marks, at each build, the active non-dummy particles whose cell lies within two cells
    of a cell holding fluid: a particle's listed neighbours lie in the cells next to its own, so a
    particle left unmarked would have no fluid in its list, nor would any particle in its list. Such
    a particle takes part in no pair pass of its own (it is neither a PPE row nor any row's
    neighbour), so it gets no list (docs/performance.md).
    """

    def __init__(self, dim, n_particles, box_lo, box_hi, cutoff, capacity, real, serial):
        self.dim = dim
        self.n = n_particles
        self.serial = serial
        self.cutoff = float(cutoff)
        self.cell = float(cutoff)
        self.lo = np.asarray(box_lo, dtype=float)
        dims = np.maximum(1, np.ceil((np.asarray(box_hi) - self.lo) / self.cell).astype(int))
        self.dims = tuple(int(v) for v in dims)
        self.n_cells = int(np.prod(self.dims))
        self.capacity = int(capacity)
        self.cell_count = ti.field(ti.i32, self.n_cells)
        self.cell_start = ti.field(ti.i32, self.n_cells + 1)
        self.cell_fill = ti.field(ti.i32, self.n_cells)
        self.block_sum = ti.field(ti.i32, (self.n_cells + SCAN_BLOCK - 1) // SCAN_BLOCK)
        self.cell_of = ti.field(ti.i32, n_particles)
        self.sorted = ti.field(ti.i32, n_particles)
        self.nbr = ti.field(ti.i32, (n_particles, self.capacity))
        self.count = ti.field(ti.i32, n_particles)
        self.x_ref = ti.Vector.field(dim, real, n_particles)     # positions the list was built at
        self.n_active = ti.field(ti.i32, ())                      # active particles at the build
        self.overflow = ti.field(ti.i32, ())
        self.max_count = ti.field(ti.i32, ())
        self.wet = ti.field(ti.i32, n_particles)
        self.wet_a = ti.field(ti.i32, self.n_cells)   # the cells holding fluid, then dilated axis by axis
        self.wet_b = ti.field(ti.i32, self.n_cells)
        self.lo_v = ti.Vector(list(self.lo), dt=real)
        self.dims_v = ti.Vector(list(self.dims), dt=ti.i32)

    @ti.func
    def cell_coord(self, xi):
        c = ti.cast(ti.floor((xi - self.lo_v) / self.cell), ti.i32)
        return ti.math.clamp(c, 0, self.dims_v - 1)

    @ti.func
    def cell_index(self, c):
        idx = c[0]
        for a in ti.static(range(1, self.dim)):
            idx = idx * self.dims_v[a] + c[a]
        return idx

    @ti.func
    def _scan_cells(self):
        """cell_start = the exclusive prefix sum of cell_count, by blocks of SCAN_BLOCK cells (the
        blocks in parallel, their totals in one task)."""
        nb = ti.static((self.n_cells + SCAN_BLOCK - 1) // SCAN_BLOCK)
        for b in range(nb):
            acc = 0
            for c in range(b * SCAN_BLOCK, ti.min(self.n_cells, (b + 1) * SCAN_BLOCK)):
                acc += self.cell_count[c]
            self.block_sum[b] = acc
        for _ in range(1):
            run = 0
            for b in range(nb):
                t = self.block_sum[b]
                self.block_sum[b] = run
                run += t
            self.cell_start[self.n_cells] = run
        for b in range(nb):
            run = self.block_sum[b]
            for c in range(b * SCAN_BLOCK, ti.min(self.n_cells, (b + 1) * SCAN_BLOCK)):
                self.cell_start[c] = run
                run += self.cell_count[c]

    @ti.kernel
    def build(self, x: ti.template(), active: ti.template(), kind: ti.template()):
        for c in range(self.n_cells):
            self.cell_count[c] = 0
            self.cell_fill[c] = 0
            self.wet_a[c] = 0
        self.overflow[None] = 0
        self.max_count[None] = 0
        self.n_active[None] = 0
        ti.loop_config(serialize=self.serial)
        for i in range(self.n):
            self.cell_of[i] = -1
            self.x_ref[i] = x[i]
            if active[i]:
                ti.atomic_add(self.n_active[None], 1)
                c = self.cell_index(self.cell_coord(x[i]))
                self.cell_of[i] = c
                ti.atomic_add(self.cell_count[c], 1)
                if kind[i] == FLUID:
                    self.wet_a[c] = 1
        if ti.static(self.serial):
            # exclusive prefix sum and stable scatter: serial, so the order is the index order
            ti.loop_config(serialize=True)
            for _ in range(1):
                acc = 0
                for c in range(self.n_cells):
                    self.cell_start[c] = acc
                    acc += self.cell_count[c]
                self.cell_start[self.n_cells] = acc
                for i in range(self.n):
                    c = self.cell_of[i]
                    if c >= 0:
                        self.sorted[self.cell_start[c] + self.cell_fill[c]] = i
                        self.cell_fill[c] += 1
        else:
            self._scan_cells()
            # scatter in any order, then each cell's particles sorted by index: the serial order
            for i in range(self.n):
                c = self.cell_of[i]
                if c >= 0:
                    k = ti.atomic_add(self.cell_fill[c], 1)
                    self.sorted[self.cell_start[c] + k] = i
            for c in range(self.n_cells):
                lo, hi = self.cell_start[c], self.cell_start[c + 1]
                for a in range(lo + 1, hi):
                    v = self.sorted[a]
                    b = a - 1
                    while b >= lo and self.sorted[b] > v:
                        self.sorted[b + 1] = self.sorted[b]
                        b -= 1
                    self.sorted[b + 1] = v
        self._mark_wet(active, kind)
        rc2 = self.cutoff * self.cutoff
        ti.loop_config(serialize=self.serial)
        for i in range(self.n):
            cnt = 0
            if self.wet[i]:
                xi = x[i]
                ci = self.cell_coord(xi)
                for off in ti.static(ti.grouped(ti.ndrange(*([(-1, 2)] * self.dim)))):
                    cc = ci + off
                    inside = True
                    for a in ti.static(range(self.dim)):
                        if cc[a] < 0 or cc[a] >= self.dims_v[a]:
                            inside = False
                    if inside:
                        c = self.cell_index(cc)
                        for s in range(self.cell_start[c], self.cell_start[c + 1]):
                            j = self.sorted[s]
                            if j != i:
                                d = x[j] - xi
                                if d.dot(d) < rc2:
                                    if cnt < self.capacity:
                                        self.nbr[i, cnt] = j
                                    cnt += 1
                if cnt > self.capacity:
                    ti.atomic_add(self.overflow[None], 1)
                ti.atomic_max(self.max_count[None], cnt)
            self.count[i] = ti.min(cnt, self.capacity)

    @ti.func
    def _dilate(self, src: ti.template(), dst: ti.template(), axis: ti.template()):
        """dst[c] = the largest src within two cells of c along ``axis``."""
        ti.loop_config(serialize=self.serial)
        for c in range(self.n_cells):
            stride = 1
            for a in ti.static(range(axis + 1, self.dim)):
                stride *= self.dims_v[a]
            k = (c // stride) % self.dims_v[axis]
            m = 0
            for d in ti.static(range(-2, 3)):
                if k + d >= 0 and k + d < self.dims_v[axis]:
                    m = ti.max(m, src[c + d * stride])
            dst[c] = m

    @ti.func
    def _mark_wet(self, active: ti.template(), kind: ti.template()):
        """wet[i]: active, not a dummy, and within two cells (along every axis) of a cell holding fluid."""
        self._dilate(self.wet_a, self.wet_b, 0)
        self._dilate(self.wet_b, self.wet_a, 1)
        if ti.static(self.dim == 3):
            self._dilate(self.wet_a, self.wet_b, 2)
        ti.loop_config(serialize=self.serial)
        for i in range(self.n):
            w = 0
            c = self.cell_of[i]
            if c >= 0 and kind[i] != DUMMY:
                w = self.wet_b[c] if ti.static(self.dim == 3) else self.wet_a[c]
            self.wet[i] = w


def default_capacity(dim: int, cutoff_l0: float) -> int:
    """Room for twice the lattice count within the cutoff (compressed regions, splashes)."""
    lattice = (math.pi * cutoff_l0 ** 2) if dim == 2 else (4.0 / 3.0 * math.pi * cutoff_l0 ** 3)
    return int(math.ceil(2.0 * lattice / 8.0) * 8)

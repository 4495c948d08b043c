"""Aggregation multigrid on the neighbour grid's cells, the PCG's ``"mg"`` preconditioner.

The levels:
- level 0 is the PPE itself (the particle rows of ``PCG``);
- level 1 has one unknown per cell of the neighbour grid: the rows of the particles in a cell
  form one aggregate;
- level l + 1 merges 2 x 2 (x 2) cells of level l, down to a few cells.

The interpolation P from a level to the next finer one is piecewise constant (every row of an
aggregate takes its aggregate's value), and the restriction is its transpose R = P^T (the sum over
the aggregate). The coarse matrices are the Galerkin products A_(l+1) = R A_l P:

    (A_(l+1))_IJ = sum over i in I, j in J of (A_l)_ij.

A cell is at least the largest radius of the neighbour list wide, so a row's entries lie in its
own cell or the 3^D around it, and every coarse matrix is a 3^D-point stencil on its cell grid
(stored as ``A[cell, s]``, s numbering the offsets). Cells with no row have a zero stencil and
take no part.

One application z = M r is a W-cycle on the finest levels (each coarser level visited twice per
visit of the finer) and a V-cycle below, with one forward Gauss-Seidel sweep before the coarse
correction and one backward sweep after it, and symmetric Gauss-Seidel sweeps from zero on the
coarsest level. Each piece is either the transpose of its partner or symmetric, so M is symmetric
positive definite and CG may use it.

**Multicolour order, the same answer serial or parallel.** The cells of each level are coloured
by the parity of their coordinates (2^D colours). Two cells of one colour are never neighbours,
so the rows (or cells) of one colour may be swept at once: the rows of a level-1 cell in order by
one thread, the cells of a colour in parallel. The PPE's rows are numbered in that order (colour,
then cell, then particle), so the Gauss-Seidel order of the sequential sweep *is* the multicolour
order, and the cycle gives bit for bit the same z on one thread, on many, or on a GPU. Every sum
is a gather in a fixed order (the rows of a cell, the children of a parent cell): no atomic adds.
The levels smaller than ``serial_below`` cells run their part of the cycle in one sequential task,
where launching a parallel loop per colour would cost more than the sweep.

Its point is that the iteration count barely grows with resolution, where SSOR's doubles with
every halving of l0 (docs/performance.md, the preconditioner study).
"""

import numpy as np
import taichi as ti

from taichi_mps.core.grid import SCAN_BLOCK      # cells per block of the prefix sums

PRE, RESTRICT, COARSE, PROLONG, POST, ZERO, TAIL = range(7)


def level_dims(dims, min_cells=8, max_levels=16):
    """The cell grids of levels 1, 2, ...: each halves the last (rounding up) until it has at most
    ``min_cells`` cells."""
    out = [tuple(int(d) for d in dims)]
    while int(np.prod(out[-1])) > min_cells and len(out) < max_levels:
        out.append(tuple((d + 1) // 2 for d in out[-1]))
    return out


def cycle_schedule(n_levels, cycle="W", w_levels=2, start=0, stop=None):
    """The cycle as a flat list of (operation, level) pairs, levels start .. n_levels: a W-cycle (two
    visits of the next coarser level) on the finest ``w_levels`` levels and a V-cycle below, where
    the levels hold so few cells that more visits cost more in their overhead than they gain.
    With ``stop``, each visit of level ``stop`` is one (TAIL, stop) entry: the part of the cycle
    that runs as one sequential task (its own schedule: ``start=stop``)."""
    ops = []

    def visit(level):
        if stop is not None and level == stop and level != start:
            ops.append((TAIL, level))
            return
        if level == n_levels:
            ops.append((COARSE, level))
            return
        ops.append((PRE, level))
        ops.append((RESTRICT, level))
        visit(level + 1)
        if cycle == "W" and level < w_levels and level + 1 < n_levels:
            visit(level + 1)
        ops.append((PROLONG, level))
        ops.append((POST, level))

    visit(start)
    return ops


def colour_order(dims):
    """The cells of a grid (flat index in C order, as the neighbour grid numbers them) sorted by
    colour sum_a (v_a mod 2) 2^a, then by index; and where each colour starts in that order."""
    n = int(np.prod(dims))
    idx = np.arange(n)
    v = np.unravel_index(idx, dims)
    colour = sum((np.asarray(v[a]) & 1) << a for a in range(len(dims)))
    order = np.lexsort((idx, colour)).astype(np.int32)
    starts = np.searchsorted(colour[order], np.arange(2 ** len(dims) + 1)).astype(np.int32)
    return order, starts


def row_order(cells, dims):
    """The order (a permutation of the rows) in which rows of the given level-1 cell coordinates
    must be numbered: by the cell's colour, then the cell, then the given order. Tests use it to
    number a matrix as the PPE assembly does."""
    cells = np.asarray(cells).reshape(len(cells), -1)
    flat = np.ravel_multi_index(tuple(cells.T), dims)
    order, _ = colour_order(dims)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return np.lexsort((np.arange(len(flat)), rank[flat]))


@ti.data_oriented
class CellMultigrid:
    def __init__(self, dim, dims, n_rows_max, real, coarse_sweeps=4, cycle="W", w_levels=2,
                 serial_below=2048):
        if cycle not in ("W", "V"):
            raise ValueError(f"multigrid cycle {cycle!r}: expected 'W' or 'V'")
        self.dim = D = int(dim)
        self.levels = level_dims(dims)
        self.n_levels = L = len(self.levels)             # coarse levels 1 .. n_levels
        self.sizes = [int(np.prod(d)) for d in self.levels]
        offs = np.concatenate([[0], np.cumsum(self.sizes)]).astype(np.int32)
        self.offs = [int(v) for v in offs]
        self.S = 3 ** D
        self.NC = 2 ** D                                 # colours
        self.center = (self.S - 1) // 2
        total = self.offs[-1]
        self.A = ti.field(real, (total, self.S))
        self.b = ti.field(real, total)
        self.x = ti.field(real, total)
        # per cell: level 1, the number of rows in it; coarser, 1 if any child holds rows
        self.cnt = ti.field(ti.i32, total)
        # per level, its cells that hold rows in colour order at [off[l-1], ...); colour k's share of
        # them starts at cbeg[l-1, k], and cbeg[l-1, NC] is how many there are
        self.act = ti.field(ti.i32, total)
        self.cbeg = ti.field(ti.i32, (L, self.NC + 1))
        self.n1 = self.sizes[0]
        self.rbeg = ti.field(ti.i32, self.n1)            # level-1 cell -> its first row
        self.room = ti.field(ti.i32, self.n1)            # level-1 cell -> matrix entries its rows need
        self.sbeg = ti.field(ti.i32, self.n1)            # and where they start
        self.total_rows = ti.field(ti.i32, ())
        self.agg = ti.field(ti.i32, n_rows_max)          # row -> its level-1 cell
        self.agg_v = ti.Vector.field(D, ti.i32, n_rows_max)   # and that cell's coordinates
        # the colour order of every level's cells, and where each colour starts in it
        corder = np.zeros(total, np.int32)
        self.cpos = []
        for lev, d in enumerate(self.levels):
            order, starts = colour_order(d)
            corder[self.offs[lev]:self.offs[lev + 1]] = order
            self.cpos.append([int(v) for v in starts])
        self.corder = ti.field(ti.i32, total)
        self.corder.from_numpy(corder)
        nblk = [(n + SCAN_BLOCK - 1) // SCAN_BLOCK for n in self.sizes]
        self.boffs = [int(v) for v in np.concatenate([[0], np.cumsum(nblk)])]
        self.nblk = nblk
        self.bsum = ti.Vector.field(3, ti.i32, self.boffs[-1])
        # level l (1-based) occupies [off[l - 1], off[l]) of the flat arrays; its dims are ld[l - 1]
        self.off = ti.field(ti.i32, L + 1)
        self.off.from_numpy(offs)
        self.ld = ti.field(ti.i32, (L, D))
        self.ld.from_numpy(np.array(self.levels, dtype=np.int32).reshape(L, D))
        # the cycle: levels above `split` in the kernel's own loops (parallel where the kernel is), the
        # levels from `split` down in one sequential task that follows the schedule `sched`
        self.split = next((lev for lev in range(1, L + 1) if self.sizes[lev - 1] <= serial_below), L + 1)
        self.coarse_sweeps = int(coarse_sweeps)
        ops = cycle_schedule(L, cycle, w_levels, stop=self.split if self.split <= L else None)
        # consecutive visits of the sequential part (a W-cycle's two) are one task, run that often
        self.ops = []
        for op in ops:
            if op[0] == TAIL and self.ops and self.ops[-1][0] == TAIL:
                self.ops[-1] = (TAIL, op[1], self.ops[-1][2] + 1)
            else:
                self.ops.append((op[0], op[1], 1))

        def expand(sched):
            out = []
            for op in sched:     # the coarsest solve: symmetric Gauss-Seidel sweeps from zero
                out += [(ZERO, op[1])] + [(PRE, op[1]), (POST, op[1])] * coarse_sweeps if op[0] == COARSE else [op]
            return out

        # the whole cycle, for the sequential kernel, and its part from `split` down
        full = expand(cycle_schedule(L, cycle, w_levels))
        tail = expand(cycle_schedule(L, cycle, w_levels, start=self.split)) if self.split <= L else []
        self.n_full, self.n_tail = len(full), len(tail)
        self.sched_full = ti.field(ti.i32, (self.n_full, 2))
        self.sched_full.from_numpy(np.array(full, dtype=np.int32).reshape(self.n_full, 2))
        self.sched_tail = ti.field(ti.i32, (max(1, self.n_tail), 2))
        if tail:
            self.sched_tail.from_numpy(np.array(tail, dtype=np.int32).reshape(self.n_tail, 2))
        self.cpos_f = ti.field(ti.i32, (L, self.NC + 1))
        self.cpos_f.from_numpy(np.array(self.cpos, dtype=np.int32))
        # gmap[a][s]: where entry s of child a's stencil (bit q of a: its offset along axis q inside
        # the parent) lands in the parent's stencil, floor((a + o) / 2) for the entry's offset o
        self.gmap_py = [[sum(((((a >> q) & 1) + (s // 3 ** q) % 3 - 1 + 2) // 2) * 3 ** q for q in range(D))
                         for s in range(self.S)] for a in range(self.NC)]
        self.gmap = ti.field(ti.i32, (self.NC, self.S))
        self.gmap.from_numpy(np.array(self.gmap_py, dtype=np.int32))
        self.sched = ti.field(ti.i32, (max(1, self.n_tail), 2))
        if tail:
            self.sched.from_numpy(np.array(tail, dtype=np.int32).reshape(self.n_tail, 2))

    def set_cells(self, coords):
        """Python scope (tests): row r's level-1 cell coordinates are coords[r]; the rows must be
        numbered in the multicolour order (``row_order``)."""
        coords = np.asarray(coords, dtype=np.int32).reshape(-1, self.dim)
        m = len(coords)
        flat = np.ravel_multi_index(tuple(coords.T), self.levels[0]).astype(np.int32)
        if not np.array_equal(row_order(coords, self.levels[0]), np.arange(m)):
            raise ValueError("the rows are not numbered in the multigrid's colour order (multigrid.row_order)")
        v = np.zeros((self.agg.shape[0], self.dim), np.int32)
        v[:m] = coords
        self.agg_v.from_numpy(v)
        idx = np.zeros(self.agg.shape[0], np.int32)
        idx[:m] = flat
        self.agg.from_numpy(idx)
        cnt = np.zeros(self.cnt.shape[0], np.int32)
        cnt[:self.n1] = np.bincount(flat, minlength=self.n1)
        self.cnt.from_numpy(cnt)
        self.room.fill(0)
        self._scan_rows_kernel()

    @ti.kernel
    def _scan_rows_kernel(self):
        self.scan_rows()

    # ------------------------------------------------------------------ cell arithmetic
    @ti.func
    def _coords(self, lev, c):
        """Cell coordinates of flat index c (within level lev >= 1); the neighbour grid's order."""
        v = ti.Vector([0] * self.dim, dt=ti.i32)
        rest = c
        for k in ti.static(range(self.dim)):
            a = self.dim - 1 - k
            d = self.ld[lev - 1, a]
            v[a] = rest % d
            rest = rest // d
        return v

    @ti.func
    def _index(self, lev, v):
        """Flat index of coordinates v at level lev, or -1 outside its grid."""
        idx = 0
        inside = 1
        for a in ti.static(range(self.dim)):
            d = self.ld[lev - 1, a]
            if v[a] < 0 or v[a] >= d:
                inside = 0
            idx = idx * d + v[a]
        return idx if inside else -1

    @ti.func
    def _child(self, lev, v, a):
        """Flat index at level lev - 1 of child a (bit q of a: the offset along axis q) of the cell of
        coordinates v at level lev, or -1 where that child is outside the grid or holds no rows."""
        cv = v * 2
        for q in ti.static(range(self.dim)):
            cv[q] += (a >> q) & 1
        c = self._index(lev - 1, cv)
        out = -1
        if c >= 0:
            if self.cnt[self.off[lev - 2] + c] > 0:
                out = c
        return out

    # ------------------------------------------------------------------ lists of cells with rows
    @ti.func
    def _scan(self, lev: ti.template()):
        """Prefix sums over level lev's cells in colour order (blocks in parallel, the block totals in
        one task): the list of cells with rows (act, cbeg) and, on level 1, each cell's first row and
        first matrix entry. Deterministic: integer sums in a fixed order."""
        o, n = ti.static(self.offs[lev - 1], self.sizes[lev - 1])
        bo, nb = ti.static(self.boffs[lev - 1], self.nblk[lev - 1])
        pos = ti.static(self.cpos[lev - 1])
        for blk in range(nb):
            acc = ti.Vector([0, 0, 0], dt=ti.i32)
            for k in range(blk * SCAN_BLOCK, ti.min(n, (blk + 1) * SCAN_BLOCK)):
                c = self.corder[o + k]
                q = self.cnt[o + c]
                acc[0] += q
                if ti.static(lev == 1):
                    acc[1] += self.room[c]
                if q > 0:
                    acc[2] += 1
            self.bsum[bo + blk] = acc
        for _ in range(1):
            run = ti.Vector([0, 0, 0], dt=ti.i32)
            for blk in range(nb):
                t = self.bsum[bo + blk]
                self.bsum[bo + blk] = run
                run += t
            for col in ti.static(range(self.NC + 1)):
                if ti.static(pos[col] >= n):
                    self.cbeg[lev - 1, col] = run[2]
            if ti.static(lev == 1):
                self.total_rows[None] = run[0]
        for blk in range(nb):
            run = self.bsum[bo + blk]
            for k in range(blk * SCAN_BLOCK, ti.min(n, (blk + 1) * SCAN_BLOCK)):
                for col in ti.static(range(self.NC)):
                    if ti.static(pos[col] < n):
                        if k == pos[col]:
                            self.cbeg[lev - 1, col] = run[2]
                c = self.corder[o + k]
                q = self.cnt[o + c]
                if ti.static(lev == 1):
                    self.rbeg[c] = run[0]
                    self.sbeg[c] = run[1]
                    run[1] += self.room[c]
                if q > 0:
                    self.act[o + run[2]] = c
                    run[2] += 1
                run[0] += q

    @ti.func
    def scan_rows(self):
        """Level 1's list from ``cnt`` (rows per cell) and ``room`` (their matrix entries): the caller
        then numbers the rows of listed cell c from rbeg[c] and their entries from sbeg[c]."""
        self._scan(1)

    # ------------------------------------------------------------------ set-up (Galerkin products)
    @ti.func
    def _add_entry(self, pcg: ti.template(), row, vi, k):
        """Entry k of a row in cell vi joins the level-1 stencil of that cell; an entry whose cells
        are not adjacent (possible only for a particle clamped into the grid's edge) is left out,
        which keeps the coarse matrix symmetric."""
        vj = self.agg_v[pcg.col[k]]
        s = 0
        near = 1
        for a in ti.static(range(self.dim)):
            d = vj[a] - vi[a]
            if d < -1 or d > 1:
                near = 0
            s += (d + 1) * 3 ** a
        if near:
            self.A[row, s] += pcg.val[k]

    @ti.func
    def _mark(self, lev, c):
        """Cell c of level lev >= 2 holds rows if any of its children does."""
        v = self._coords(lev, c)
        any_ = 0
        for a in range(self.NC):
            if self._child(lev, v, a) >= 0:
                any_ = 1
        self.cnt[self.off[lev - 1] + c] = any_

    @ti.func
    def _galerkin_cell(self, lev, p):
        """The stencil of cell p at level lev >= 2 from its children's."""
        fo, co = self.off[lev - 2], self.off[lev - 1]
        for s in range(self.S):
            self.A[co + p, s] = 0.0
        v = self._coords(lev, p)
        for a in range(self.NC):
            c = self._child(lev, v, a)
            if c >= 0:
                self._gather_child(fo + c, co + p, a)

    @ti.func
    def setup(self, pcg: ti.template(), serial: ti.template()):
        """The coarse matrices of the current PPE (its rows numbered and ``scan_rows`` done): level 1's
        stencils from the rows, then level by level the list of cells with rows and each cell's
        stencil from its children's. Each cell gathers its own sums. ``serial``: all in one task
        (the serial kernel); else the levels above ``split`` in parallel loops of their own."""
        for k in range(self.cbeg[0, self.NC]):
            c = self.act[k]
            for s in range(self.S):
                self.A[c, s] = 0.0
            for r in range(self.rbeg[c], self.rbeg[c] + self.cnt[c]):
                vi = self.agg_v[r]
                self.A[c, self.center] += pcg.diag[r]
                for e in range(pcg.beg[r], pcg.beg[r] + pcg.nlo[r]):
                    self._add_entry(pcg, c, vi, e)
                for e in range(pcg.ubeg[r], pcg.uend[r]):
                    self._add_entry(pcg, c, vi, e)
        first = 2
        if ti.static(not serial):
            for lev in ti.static(range(2, min(self.split, self.n_levels + 1))):
                for c in range(self.sizes[lev - 1]):
                    self._mark(lev, c)
                self._scan(lev)
                for k in range(self.cbeg[lev - 1, self.NC]):
                    self._galerkin_cell(lev, self.act[self.offs[lev - 1] + k])
            first = ti.static(max(2, self.split))
        for _ in range(1):
            for lev in range(first, self.n_levels + 1):
                o = self.off[lev - 1]
                n = self.off[lev] - o
                for c in range(n):
                    self._mark(lev, c)
                na = 0                                  # the list, in colour order
                col = 0
                for k in range(n):
                    while col <= self.NC and self.cpos_f[lev - 1, col] == k:
                        self.cbeg[lev - 1, col] = na
                        col += 1
                    c = self.corder[o + k]
                    if self.cnt[o + c] > 0:
                        self.act[o + na] = c
                        na += 1
                while col <= self.NC:
                    self.cbeg[lev - 1, col] = na
                    col += 1
                for k in range(na):
                    self._galerkin_cell(lev, self.act[o + k])

    @ti.func
    def _gather_child(self, src, dst, a):
        """Child a's stencil joins its parent's: the child's neighbour at offset o lies in the parent's
        neighbour floor((a + o) / 2) (``gmap``)."""
        for s in range(self.S):
            self.A[dst, self.gmap[a, s]] += self.A[src, s]

    # ------------------------------------------------------------------ per-cell pieces
    @ti.func
    def _stencil_dot(self, lev, c):
        """sum over the off-centre stencil of cell c (level lev) of A x."""
        o = self.off[lev - 1]
        v = self._coords(lev, c)
        acc = 0.0
        if ti.static(self.dim == 2):            # unrolled: the sweeps' inner loop
            d1 = self.ld[lev - 1, 1]
            in0 = ti.Vector([v[0] > 0, True, v[0] < self.ld[lev - 1, 0] - 1])
            in1 = ti.Vector([v[1] > 0, True, v[1] < d1 - 1])
            for s in ti.static(range(self.S)):
                if ti.static(s != self.center):
                    if in0[s % 3] and in1[s // 3]:
                        acc += self.A[o + c, s] * self.x[o + c + (s % 3 - 1) * d1 + (s // 3 - 1)]
        else:                                   # a loop: 27 unrolled entries make 3D compile for a minute
            for s in range(self.S):
                nb = c
                stride = 1
                inside = s != self.center
                for k in ti.static(range(self.dim)):
                    a = self.dim - 1 - k                     # the last axis varies fastest
                    d = (s // 3 ** a) % 3 - 1
                    if v[a] + d < 0 or v[a] + d >= self.ld[lev - 1, a]:
                        inside = False
                    nb += d * stride
                    stride *= self.ld[lev - 1, a]
                if inside:
                    acc += self.A[o + c, s] * self.x[o + nb]
        return acc

    @ti.func
    def _relax(self, lev, c):
        o = self.off[lev - 1]
        self.x[o + c] = (self.b[o + c] - self._stencil_dot(lev, c)) / self.A[o + c, self.center]

    @ti.func
    def _restrict_cell(self, lev, p):
        """b of parent p (level lev + 1) = the sum over its children of b - A x at level lev; its x = 0."""
        fo, co = self.off[lev - 1], self.off[lev]
        v = self._coords(lev + 1, p)
        acc = 0.0
        for a in range(self.NC):
            c = self._child(lev + 1, v, a)
            if c >= 0:
                acc += self.b[fo + c] - self.A[fo + c, self.center] * self.x[fo + c] - self._stencil_dot(lev, c)
        self.b[co + p] = acc
        self.x[co + p] = 0.0

    @ti.func
    def _prolong_cell(self, lev, c):
        """x of cell c (level lev >= 1) += x of its parent."""
        self.x[self.off[lev - 1] + c] += self.x[self.off[lev] + self._index(lev + 1, self._coords(lev, c) // 2)]

    @ti.func
    def _row_sweep(self, pcg: ti.template(), c, r: ti.template(), z: ti.template(), forward: ti.template()):
        """Gauss-Seidel on the rows of level-1 cell c, in order (forward, from z = 0 on the rows not
        yet swept: the lower part only) or in reverse."""
        r0 = self.rbeg[c]
        n = self.cnt[c]
        for j in range(n):
            if ti.static(forward):
                i = r0 + j
                z[i] = (r[i] - pcg._lower_dot(i, z)) / pcg.diag[i]
            else:
                i = r0 + n - 1 - j
                z[i] = (r[i] - pcg._lower_dot(i, z) - pcg._upper_dot(i, z)) / pcg.diag[i]

    # ------------------------------------------------------------------ the cycle, level by level
    @ti.func
    def _op(self, pcg: ti.template(), op: ti.template(), lev: ti.template(), times: ti.template(),
            r: ti.template(), z: ti.template()):
        """One operation of the cycle at level lev, as loops of their own: parallel over the cells of
        a colour where the kernel is parallel."""
        if ti.static(op == PRE or op == POST):
            fwd = ti.static(op == PRE)
            for cc in ti.static(range(self.NC)):
                col = ti.static(cc if fwd else self.NC - 1 - cc)
                if ti.static(lev == 0):
                    lo0 = self.cbeg[0, col]
                    for q in range(lo0, lo0 + (self.cbeg[0, col + 1] - lo0) * pcg._live()):
                        self._row_sweep(pcg, self.act[q], r, z, fwd)
                else:
                    o = ti.static(self.offs[lev - 1])
                    lo, hi = self.cbeg[lev - 1, col], self.cbeg[lev - 1, col + 1]
                    for j in range((hi - lo) * pcg._live()):
                        q = lo + j if ti.static(fwd) else hi - 1 - j
                        self._relax(lev, self.act[o + q])
        elif ti.static(op == RESTRICT):
            co = ti.static(self.offs[lev])
            for k in range(self.cbeg[lev, self.NC] * pcg._live()):
                p = self.act[co + k]
                if ti.static(lev == 0):
                    # after the forward sweep from z = 0, (D + L) z = r, so r - A z = -U z: half a product
                    acc = 0.0
                    for i in range(self.rbeg[p], self.rbeg[p] + self.cnt[p]):
                        acc -= pcg._upper_dot(i, z)
                    self.b[p] = acc
                    self.x[p] = 0.0
                else:
                    self._restrict_cell(lev, p)
        elif ti.static(op == PROLONG):
            if ti.static(lev == 0):
                for i in range(pcg.nrows[None] * pcg._live()):
                    z[i] += self.x[self.agg[i]]
            else:
                o = ti.static(self.offs[lev - 1])
                for k in range(self.cbeg[lev - 1, self.NC] * pcg._live()):
                    self._prolong_cell(lev, self.act[o + k])
        elif ti.static(op == COARSE):
            o = ti.static(self.offs[lev - 1])
            for k in range(self.cbeg[lev - 1, self.NC] * pcg._live()):
                self.x[o + self.act[o + k]] = 0.0
            for _ in ti.static(range(self.coarse_sweeps)):
                self._op(pcg, PRE, lev, 1, r, z)
                self._op(pcg, POST, lev, 1, r, z)
        else:
            self._run(pcg, r, z, self.sched_tail, self.n_tail, times)

    @ti.func
    def _run(self, pcg: ti.template(), r: ti.template(), z: ti.template(), sched: ti.template(),
             n_ops: ti.template(), times: ti.template()):
        """The operations of ``sched``, ``times`` times over, in one sequential task. The same
        arithmetic in the same order as ``_op``'s loops: the rows and cells in colour order."""
        for _ in range(pcg._live()):
            for kk in range(n_ops * times):
                k = kk % n_ops
                op, lev = sched[k, 0], sched[k, 1]
                if lev == 0:
                    m = pcg.nrows[None]
                    if op == PRE:
                        for i in range(m):
                            z[i] = (r[i] - pcg._lower_dot(i, z)) / pcg.diag[i]
                    elif op == POST:
                        for j in range(m):
                            i = m - 1 - j
                            z[i] = (r[i] - pcg._lower_dot(i, z) - pcg._upper_dot(i, z)) / pcg.diag[i]
                    elif op == RESTRICT:
                        for j in range(self.cbeg[0, self.NC]):
                            p = self.act[j]
                            acc = 0.0
                            for i in range(self.rbeg[p], self.rbeg[p] + self.cnt[p]):
                                acc -= pcg._upper_dot(i, z)
                            self.b[p] = acc
                            self.x[p] = 0.0
                    elif op == PROLONG:
                        for i in range(m):
                            z[i] += self.x[self.agg[i]]
                else:
                    o = self.off[lev - 1]
                    n = self.cbeg[lev - 1, self.NC]
                    if op == PRE or op == POST:
                        for j in range(n):
                            q = j if op == PRE else n - 1 - j
                            self._relax(lev, self.act[o + q])
                    elif op == RESTRICT:
                        co = self.off[lev]
                        for j in range(self.cbeg[lev, self.NC]):
                            self._restrict_cell(lev, self.act[co + j])
                    elif op == PROLONG:
                        for j in range(n):
                            self._prolong_cell(lev, self.act[o + j])
                    else:
                        for j in range(n):
                            self.x[o + self.act[o + j]] = 0.0

    @ti.func
    def apply(self, pcg: ti.template(), r: ti.template(), z: ti.template(), serial: ti.template()):
        """z = M r: one cycle from z = 0. ``serial``: the whole cycle in one task; else the levels
        above ``split`` in parallel loops, one per colour of a sweep."""
        for i in range(pcg.nrows[None] * pcg._live()):
            z[i] = 0.0
        if ti.static(serial):
            self._run(pcg, r, z, self.sched_full, self.n_full, 1)
        else:
            for k in ti.static(range(len(self.ops))):
                self._op(pcg, self.ops[k][0], self.ops[k][1], self.ops[k][2], r, z)

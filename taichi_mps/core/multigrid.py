"""Aggregation multigrid on the neighbour grid's cells, the PCG's ``"mg"`` preconditioner.

The levels:
- level 0 is the PPE itself (the particle rows of ``PCG``);
- level 1 has one unknown per cell of the neighbour grid: the rows of the particles in a cell
  form one aggregate, and ``agg[r]`` is row r's cell;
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
visit of the finer) and a V-cycle below,
with one forward Gauss-Seidel sweep before the coarse correction and one backward sweep after it,
and symmetric Gauss-Seidel sweeps from zero on the coarsest level. Each piece is either the
transpose of its partner or symmetric, so M is symmetric positive definite and CG may use it.
The sweeps are sequential: the cycle runs inside the PCG's single serial kernel (the CPU).

Its point is that the iteration count barely grows with resolution, where SSOR's doubles with
every halving of l0 (docs/performance.md, the preconditioner study).
"""

import numpy as np
import taichi as ti

PRE, RESTRICT, COARSE, PROLONG, POST, ZERO = range(6)


def level_dims(dims, min_cells=8, max_levels=16):
    """The cell grids of levels 1, 2, ...: each halves the last (rounding up) until it has at most
    ``min_cells`` cells."""
    out = [tuple(int(d) for d in dims)]
    while int(np.prod(out[-1])) > min_cells and len(out) < max_levels:
        out.append(tuple((d + 1) // 2 for d in out[-1]))
    return out


def cycle_schedule(n_levels, cycle="W", w_levels=2):
    """The cycle as a flat list of (operation, level) pairs, levels 0 .. n_levels: a W-cycle (two
    visits of the next coarser level) on the finest ``w_levels`` levels and a V-cycle below, where
    the levels hold so few cells that more visits cost more in their overhead than they gain."""
    ops = []

    def visit(level):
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

    visit(0)
    return ops


def stencil_index(o):
    """Index of offset o (each component in -1, 0, 1) in the 3^D stencil: sum (o_k + 1) 3^k."""
    return sum((v + 1) * 3 ** k for k, v in enumerate(o))


@ti.data_oriented
class CellMultigrid:
    def __init__(self, dim, dims, n_rows_max, real, coarse_sweeps=4, cycle="W", w_levels=2):
        if cycle not in ("W", "V"):
            raise ValueError(f"multigrid cycle {cycle!r}: expected 'W' or 'V'")
        self.dim = int(dim)
        self.levels = level_dims(dims)
        self.n_levels = len(self.levels)                 # coarse levels 1 .. n_levels
        sizes = [int(np.prod(d)) for d in self.levels]
        offs = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int32)
        self.S = 3 ** self.dim
        self.center = (self.S - 1) // 2
        total = int(offs[-1])
        self.A = ti.field(real, (total, self.S))
        self.b = ti.field(real, total)
        self.x = ti.field(real, total)
        self.act = ti.field(ti.i32, total)               # level l's cells that hold rows, at [off[l-1], ...)
        self.nact = ti.field(ti.i32, self.n_levels)
        self.mark = ti.field(ti.i32, total)
        self.nbr = ti.field(ti.i32, (total, self.S))     # per listed cell: its stencil's cells (-1: none)
        self.agg = ti.field(ti.i32, n_rows_max)          # row -> its level-1 cell
        self.agg_v = ti.Vector.field(self.dim, ti.i32, n_rows_max)   # and that cell's coordinates
        self.t0 = ti.field(real, n_rows_max)
        # level l (1-based) occupies [off[l - 1], off[l]) of the flat arrays; its dims are ld[l - 1]
        self.off = ti.field(ti.i32, self.n_levels + 1)
        self.off.from_numpy(offs)
        self.ld = ti.field(ti.i32, (self.n_levels, self.dim))
        self.ld.from_numpy(np.array(self.levels, dtype=np.int32).reshape(self.n_levels, self.dim))
        ops = []
        for op in cycle_schedule(self.n_levels, cycle, w_levels):
            # the coarsest solve: symmetric Gauss-Seidel sweeps from zero, written out as sweeps
            ops += [(ZERO, op[1])] + [(PRE, op[1]), (POST, op[1])] * coarse_sweeps if op[0] == COARSE else [op]
        self.n_ops = len(ops)
        self.sched = ti.field(ti.i32, (self.n_ops, 2))
        self.sched.from_numpy(np.array(ops, dtype=np.int32).reshape(self.n_ops, 2))

    @ti.func
    def set_row_cell(self, r, v):
        """Row r's aggregate is the level-1 cell of coordinates v (the neighbour grid's cell)."""
        self.agg_v[r] = v
        self.agg[r] = self._index(1, v)

    def set_cells(self, coords):
        """Python scope (tests): row r's level-1 cell coordinates are coords[r]."""
        coords = np.asarray(coords, dtype=np.int32).reshape(-1, self.dim)
        v = np.zeros((self.agg.shape[0], self.dim), np.int32)
        v[:len(coords)] = coords
        self.agg_v.from_numpy(v)
        idx = np.zeros(self.agg.shape[0], np.int32)
        idx[:len(coords)] = np.ravel_multi_index(tuple(coords.T), self.levels[0])
        self.agg.from_numpy(idx)

    # ------------------------------------------------------------------ cell arithmetic
    @ti.func
    def _offset(self, s):
        """Offset of stencil entry s: component q is (s // 3^q) % 3 - 1."""
        v = ti.Vector([0] * self.dim, dt=ti.i32)
        for q in ti.static(range(self.dim)):
            v[q] = (s // 3 ** q) % 3 - 1
        return v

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
    def _activate(self, lev, c):
        """Cell c of level lev joins that level's list of cells with rows (once)."""
        o = self.off[lev - 1]
        if self.mark[o + c] == 0:
            self.mark[o + c] = 1
            k = self.nact[lev - 1]
            self.act[o + k] = c
            self.nact[lev - 1] += 1
            v = self._coords(lev, c)
            for s in range(self.S):
                self.nbr[o + k, s] = self._index(lev, v + self._offset(s))

    @ti.func
    def setup(self, pcg: ti.template()):
        """The coarse matrices of the current PPE: level 1 from the rows, then level by level.
        Only cells that hold rows are listed and touched, so the cost follows the rows, not the
        grid (most of which is air or wall)."""
        for lev in range(1, self.n_levels + 1):
            o = self.off[lev - 1]
            for k in range(self.nact[lev - 1]):
                c = self.act[o + k]
                self.mark[o + c] = 0
                for s in range(self.S):
                    self.A[o + c, s] = 0.0
            self.nact[lev - 1] = 0
        o1 = self.off[0]
        for r in range(pcg.nrows[None]):
            ci = self.agg[r]
            self._activate(1, ci)
            vi = self.agg_v[r]
            self.A[o1 + ci, self.center] += pcg.diag[r]
            for k in range(pcg.beg[r], pcg.beg[r] + pcg.nlo[r]):
                self._add_entry(pcg, o1 + ci, vi, k)
            for k in range(pcg.ubeg[r], pcg.uend[r]):
                self._add_entry(pcg, o1 + ci, vi, k)
        for lev in range(2, self.n_levels + 1):
            fo, co = self.off[lev - 2], self.off[lev - 1]
            for k in range(self.nact[lev - 2]):
                c = self.act[fo + k]
                v = self._coords(lev - 1, c)
                parent = self._index(lev, v // 2)
                self._activate(lev, parent)
                a = v % 2
                for s in range(self.S):
                    o_s = self._offset(s)
                    t = 0
                    for q in ti.static(range(self.dim)):
                        # the neighbour c + o lies in the parent's neighbour floor((a + o) / 2)
                        t += ((a[q] + o_s[q] + 2) // 2) * 3 ** q
                    self.A[co + parent, t] += self.A[fo + c, s]

    # ------------------------------------------------------------------ smoothing
    @ti.func
    def _stencil_dot(self, o, k, c):
        """sum over the off-centre stencil of listed cell k (cell c) of A x."""
        acc = 0.0
        if ti.static(self.dim == 2):            # unrolled: the sweeps' inner loop
            for s in ti.static(range(self.S)):
                if ti.static(s != self.center):
                    nb = self.nbr[o + k, s]
                    if nb >= 0:
                        acc += self.A[o + c, s] * self.x[o + nb]
        else:                                   # a loop: 27 unrolled entries make 3D compile for a minute
            for s in range(self.S):
                nb = self.nbr[o + k, s]
                if s != self.center and nb >= 0:
                    acc += self.A[o + c, s] * self.x[o + nb]
        return acc

    @ti.func
    def _relax_cell(self, lev, k):
        o = self.off[lev - 1]
        c = self.act[o + k]
        self.x[o + c] = (self.b[o + c] - self._stencil_dot(o, k, c)) / self.A[o + c, self.center]

    @ti.func
    def _sweep(self, pcg: ti.template(), lev, r: ti.template(), z: ti.template(), forward):
        """One Gauss-Seidel sweep at level lev (0: the rows, solving A z = r), forward or backward."""
        if lev == 0:
            m = pcg.nrows[None]
            if forward:         # level 0 is swept forward once per cycle, from z = 0: no upper part
                for i in range(m):
                    z[i] = (r[i] - pcg._lower_dot(i, z)) / pcg.diag[i]
            else:
                for k in range(m):
                    i = m - 1 - k
                    z[i] = (r[i] - pcg._lower_dot(i, z) - pcg._upper_dot(i, z)) / pcg.diag[i]
        else:
            o = self.off[lev - 1]
            n = self.nact[lev - 1]
            for k in range(n):
                self._relax_cell(lev, k if forward else n - 1 - k)


    @ti.func
    def _restrict(self, pcg: ti.template(), lev, r: ti.template(), z: ti.template()):
        """b of level lev + 1 = R (b - A x) of level lev; x of level lev + 1 = 0."""
        co = self.off[lev]
        for k in range(self.nact[lev]):
            c = self.act[co + k]
            self.b[co + c] = 0.0
            self.x[co + c] = 0.0
        if lev == 0:
            # after the forward sweep from z = 0, (D + L) z = r, so r - A z = -U z: half a product
            for i in range(pcg.nrows[None]):
                self.b[co + self.agg[i]] -= pcg._upper_dot(i, z)
        else:
            fo = self.off[lev - 1]
            for k in range(self.nact[lev - 1]):
                c = self.act[fo + k]
                parent = self._index(lev + 1, self._coords(lev, c) // 2)
                self.b[co + parent] += self.b[fo + c] - self.A[fo + c, self.center] * self.x[fo + c] \
                    - self._stencil_dot(fo, k, c)

    @ti.func
    def _prolong(self, pcg: ti.template(), lev, z: ti.template()):
        """x of level lev += P x of level lev + 1."""
        co = self.off[lev]
        if lev == 0:
            for i in range(pcg.nrows[None]):
                z[i] += self.x[co + self.agg[i]]
        else:
            fo = self.off[lev - 1]
            for k in range(self.nact[lev - 1]):
                c = self.act[fo + k]
                self.x[fo + c] += self.x[co + self._index(lev + 1, self._coords(lev, c) // 2)]

    @ti.func
    def apply(self, pcg: ti.template(), r: ti.template(), z: ti.template()):
        """z = M r: one cycle from z = 0 (serial loops)."""
        for i in range(pcg.nrows[None]):
            z[i] = 0.0
        for k in range(self.n_ops):
            op, lev = self.sched[k, 0], self.sched[k, 1]
            if op == PRE or op == POST:
                self._sweep(pcg, lev, r, z, op == PRE)
            elif op == RESTRICT:
                self._restrict(pcg, lev, r, z)
            elif op == PROLONG:
                self._prolong(pcg, lev, z)
            else:
                o = self.off[lev - 1]
                for j in range(self.nact[lev - 1]):
                    self.x[o + self.act[o + j]] = 0.0

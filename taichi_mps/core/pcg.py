"""Preconditioned conjugate gradient in Taichi for the sign-flipped PPE (eq. 7).

The matrix is stored row by row in one pair of flat arrays (``col``, ``val``): row r owns the
segment [beg[r], uend[r]), holds its off-diagonal entries with col < r ("lower") at
[beg[r], beg[r] + nlo[r]) and those with col > r ("upper") at [ubeg[r], uend[r]), and its
diagonal in ``diag[r]``; ``nrows`` rows are in use. The caller (the PPE assembly) sizes each
segment by the particle's neighbour count and fills lower entries from the front and upper ones
from the back, so a triangular sweep reads a contiguous run and a product streams through
memory (about twice as fast on the CPU as padded rows). Convergence: ||b - A x|| <= tol ||b||.

Two execution modes share the per-row code: *serial* runs the whole solve in one kernel
launch (fastest on the CPU for scenes of a few thousand unknowns, where each parallel task
costs more in thread wake-ups than its arithmetic), *parallel* launches one kernel per
``check_every`` iterations with the CG scalars kept in fields (GPUs, large scenes).

Preconditioners: ``"jacobi"`` (both modes), ``"mg"`` (both modes, the same answer bit for bit: the
multicolour aggregation multigrid of ``multigrid.py``, whose iterations barely grow with resolution;
the caller numbers the rows in its colour order) and ``"ssor"`` (serial mode
only): symmetric SOR,
M = (D/w + L) (D/w)^-1 (D/w + U), applied with Eisenstat's trick (Eisenstat 1981, SIAM J. Sci.
Stat. Comput. 2:1). CG then runs on the split system A^ = (D/w + L)^-1 A (D/w + U)^-1 with the
preconditioner z = (D/w) r^, and one product A^ v costs one backward and one forward triangular
sweep, together the work of a single product A v:

    t = (D/w + U)^-1 v,   A^ v = t + (D/w + L)^-1 (v + (D - 2D/w) t).

The solution is carried untransformed (x += alpha t), and convergence is tested on the true
residual r = (D/w + L) r^ every ``check_every`` iterations, so the criterion is the same as
Jacobi's. The rows' order matters to SSOR: the caller numbers them lexicographically (by height,
then x), which on the PPE of a dam break needs about a third of Jacobi's iterations.

``"dilu"`` (serial mode only) is a diagonal incomplete factorisation in the same form,
M = (D~ + L) D~^-1 (D~ + U), with the pivots D~ from one pass over the lower triangle instead of
D/w (``_pivots``; relaxed between D-ILU and modified ILU by ``ilu_alpha``); the sweeps are SSOR's
with D~ in place of D/w, so an iteration costs the same.
"""

import taichi as ti

RZ, RR, BB, PQ, ALPHA, BETA, RZNEW, TOL2 = range(8)
REDUCE_BLOCK = 128      # rows per partial sum of the multigrid PCG's dot products
PIVOT_MIN = 1e-6        # D-ILU: the least pivot kept, as a share of the row's diagonal


@ti.data_oriented
class PCG:
    def __init__(self, n_max, capacity, real, serial, tol, max_iter, check_every=4,
                 preconditioner="jacobi", omega=1.6, cells=None, mg_options=None, ilu_alpha=1.0):
        if preconditioner not in ("jacobi", "ssor", "dilu", "mg"):
            raise ValueError(f"preconditioner {preconditioner!r}: expected 'jacobi', 'ssor', 'dilu' or 'mg'")
        if preconditioner in ("ssor", "dilu") and not serial:
            raise ValueError(f"the {preconditioner!r} preconditioner needs serial loops (CPU); "
                             "use 'jacobi' in parallel mode")
        if preconditioner == "mg" and cells is None:
            raise ValueError("the 'mg' preconditioner needs the cell grid: cells = (dim, dims)")
        if not 0.0 < omega < 2.0:
            raise ValueError(f"SSOR omega = {omega}: expected 0 < omega < 2")
        if not 0.0 <= ilu_alpha <= 1.0:
            raise ValueError(f"D-ILU alpha = {ilu_alpha}: expected 0 <= alpha <= 1")
        self.preconditioner = preconditioner
        # D-ILU shares SSOR's Eisenstat sweeps: only the pivots D~ differ (D/w for SSOR)
        self.ssor = preconditioner in ("ssor", "dilu")
        self.dilu = preconditioner == "dilu"
        self.ilu_alpha = float(ilu_alpha)
        self.omega = float(omega)
        self.n_max = int(n_max)
        self.capacity = int(capacity)
        self.serial = bool(serial)
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self.check_every = int(check_every)
        self.nrows = ti.field(ti.i32, ())
        self.col = ti.field(ti.i32, n_max * capacity)
        self.val = ti.field(real, n_max * capacity)
        self.beg = ti.field(ti.i32, n_max)
        self.nlo = ti.field(ti.i32, n_max)
        self.ubeg = ti.field(ti.i32, n_max)
        self.uend = ti.field(ti.i32, n_max)
        self.diag = ti.field(real, n_max)
        self.b = ti.field(real, n_max)
        self.x = ti.field(real, n_max)
        self.r = ti.field(real, n_max)
        self.z = ti.field(real, n_max)
        self.p = ti.field(real, n_max)
        self.q = ti.field(real, n_max)
        if self.ssor:
            self.t = ti.field(real, n_max)
            self.dtil = ti.field(real, n_max if self.dilu else 1)   # D-ILU's pivots D~ (SSOR's D/w: as it goes)
            self.cdg = ti.field(real, n_max if self.dilu else 1)    # D - 2 D~, the forward sweep's
            self.dinv = ti.field(real, n_max)   # 1 / D~
            self.y = ti.field(real, n_max)
        self.has_mg = preconditioner == "mg"     # a plain bool, for ti.static in the caller's kernels
        self.mg = None
        if self.has_mg:
            from .multigrid import CellMultigrid
            # the caller numbers the rows in the multigrid's colour order (mg.scan_rows, then agg)
            self.mg = CellMultigrid(cells[0], cells[1], n_max, real, **(mg_options or {}))
            self.part = ti.field(real, (n_max + REDUCE_BLOCK - 1) // REDUCE_BLOCK)
        self.s = ti.field(real, 8)
        self.iters = ti.field(ti.i32, ())
        self.last_iters = {}                 # slot -> its last solve's iterations (the parallel first batch)
        self.flag_reads = 0                  # host reads of the stop flag in the last solve (parallel mode)
        self.done = ti.field(ti.i32, ())
        self.residual = ti.field(real, ())

    # ------------------------------------------------------------------ per-row pieces
    @ti.func
    def _apply(self, i, v: ti.template()):
        """(A v)_i."""
        return self.diag[i] * v[i] + self._lower_dot(i, v) + self._upper_dot(i, v)

    @ti.func
    def _lower_dot(self, i, v: ti.template()):
        """sum over j < i of A_ij v_j."""
        acc = 0.0
        for k in range(self.beg[i], self.beg[i] + self.nlo[i]):
            acc += self.val[k] * v[self.col[k]]
        return acc

    @ti.func
    def _upper_dot(self, i, v: ti.template()):
        """sum over j > i of A_ij v_j."""
        acc = 0.0
        for k in range(self.ubeg[i], self.uend[i]):
            acc += self.val[k] * v[self.col[k]]
        return acc

    def set_rows(self, rows, diag):
        """Load a matrix from Python: rows[r] = list of (col, value) off-diagonal entries (tests)."""
        import numpy as np
        m = len(rows)
        beg, nlo, ubeg, uend = (np.zeros(self.n_max, np.int32) for _ in range(4))
        col = np.zeros(self.n_max * self.capacity, np.int32)
        val = np.zeros(self.n_max * self.capacity)
        k = 0
        for r, entries in enumerate(rows):
            lo = [e for e in entries if e[0] < r]
            up = [e for e in entries if e[0] > r]
            beg[r] = k
            nlo[r] = len(lo)
            for c, v in lo + up:
                col[k], val[k] = c, v
                k += 1
            ubeg[r] = beg[r] + len(lo)
            uend[r] = k
        for f, a in ((self.beg, beg), (self.nlo, nlo), (self.ubeg, ubeg), (self.uend, uend), (self.col, col),
                     (self.val, val)):
            f.from_numpy(a)
        d = np.zeros(self.n_max)
        d[:m] = diag
        self.diag.from_numpy(d)
        self.nrows[None] = m

    @ti.func
    def _init_row(self, i):
        self.r[i] = self.b[i] - self._apply(i, self.x)
        self.z[i] = self.r[i] / self.diag[i]
        self.p[i] = self.z[i]
        self.s[RZ] += self.r[i] * self.z[i]
        self.s[RR] += self.r[i] * self.r[i]
        self.s[BB] += self.b[i] * self.b[i]

    @ti.func
    def _q_row(self, i):
        self.q[i] = self._apply(i, self.p)
        self.s[PQ] += self.p[i] * self.q[i]

    @ti.func
    def _update_row(self, i, alpha):
        self.x[i] += alpha * self.p[i]
        self.r[i] -= alpha * self.q[i]
        self.z[i] = self.r[i] / self.diag[i]
        self.s[RZNEW] += self.r[i] * self.z[i]
        self.s[RR] += self.r[i] * self.r[i]

    @ti.func
    def _start(self):
        for k in ti.static(range(8)):
            self.s[k] = 0.0
        self.iters[None] = 0
        self.done[None] = 0

    @ti.func
    def _finish_init(self):
        self.s[TOL2] = self.tol * self.tol * self.s[BB]
        if self.s[BB] == 0.0 or self.s[RR] <= self.s[TOL2]:
            self.done[None] = 1

    @ti.func
    def _alpha(self):
        a = 0.0
        if self.s[PQ] > 0.0:
            a = self.s[RZ] / self.s[PQ]
        self.s[ALPHA] = a
        self.s[RZNEW] = 0.0
        self.s[RR] = 0.0
        return a

    @ti.func
    def _beta(self):
        bt = 0.0
        if self.s[RZ] > 0.0:
            bt = self.s[RZNEW] / self.s[RZ]
        self.s[RZ] = self.s[RZNEW]
        self.s[BETA] = bt
        self.iters[None] += 1
        if self.s[RR] <= self.s[TOL2] or self.iters[None] >= self.max_iter or self.s[PQ] <= 0.0:
            self.done[None] = 1
        return bt

    @ti.func
    def _finish(self):
        res = 0.0
        if self.s[BB] > 0.0:
            res = ti.sqrt(self.s[RR] / self.s[BB])
        self.residual[None] = res

    # ------------------------------------------------------------------ serial: one launch
    @ti.kernel
    def _solve_serial(self):
        ti.loop_config(serialize=True)
        for _ in range(1):
            m = self.nrows[None]
            self._start()
            for i in range(m):
                self._init_row(i)
            self._finish_init()
            if self.s[BB] == 0.0:
                for i in range(m):
                    self.x[i] = 0.0
            while self.done[None] == 0:
                self.s[PQ] = 0.0
                for i in range(m):
                    self._q_row(i)
                a = self._alpha()
                for i in range(m):
                    self._update_row(i, a)
                bt = self._beta()
                for i in range(m):
                    self.p[i] = self.z[i] + bt * self.p[i]
            self._finish()

    # ------------------------------------------------------------------ serial SSOR (Eisenstat)
    @ti.func
    def _true_rr(self, m, w):
        """|r|^2 of the true residual r = (D~ + L) r^ (r^ held in r)."""
        rr = 0.0
        for i in range(m):
            ri = 0.0
            if ti.static(self.dilu):
                ri = self.dtil[i] * self.r[i] + self._lower_dot(i, self.r)
            else:       # SSOR's own expressions, kept as they were: the same bits as before D-ILU
                ri = self.diag[i] / w * self.r[i] + self._lower_dot(i, self.r)
            rr += ri * ri
        return rr

    @ti.func
    def _scale(self, i, v, w):
        """(D~ v)_i; SSOR's (D/w) in its original order of operations."""
        res = 0.0
        if ti.static(self.dilu):
            res = v * self.dtil[i]
        else:
            res = v * self.diag[i] / w
        return res

    @ti.func
    def _pivots(self, m, w):
        """The pivots D~ of M = (D~ + L) D~^-1 (D~ + U). SSOR: D/w. D-ILU (Pommerell's diagonal ILU,
        relaxed): D~_i = a_ii - sum_{j<i} a_ij (alpha s_j + (1 - alpha) a_ji) / D~_j, s_j = sum_{k>j} a_jk
        the upper part of row j's sum; alpha = 0 keeps the diagonal of A (D-ILU), alpha = 1 its row
        sums (modified ILU), whose condition number grows as h^-1 where D-ILU's grows as h^-2. Any
        positive pivots make M symmetric positive definite; a pivot below PIVOT_MIN a_ii (lost to
        cancellation) is replaced by a_ii."""
        if ti.static(self.dilu):
            a = self.ilu_alpha
            for i in range(m):
                su = 0.0
                for k in range(self.ubeg[i], self.uend[i]):
                    su += self.val[k]
                self.y[i] = su
            for i in range(m):
                acc = 0.0
                for k in range(self.beg[i], self.beg[i] + self.nlo[i]):
                    j = self.col[k]
                    acc += self.val[k] * (a * self.y[j] + (1.0 - a) * self.val[k]) * self.dinv[j]
                dt = self.diag[i] - acc
                if dt < PIVOT_MIN * self.diag[i]:
                    dt = self.diag[i]      # a pivot lost to cancellation: the row's own diagonal keeps M positive
                self.dtil[i] = dt
                self.dinv[i] = 1.0 / dt
                self.cdg[i] = self.diag[i] - 2.0 * dt
        else:
            for i in range(m):
                self.dinv[i] = w / self.diag[i]

    @ti.kernel
    def _solve_ssor(self):
        ti.loop_config(serialize=True)
        for _ in range(1):
            m = self.nrows[None]
            w = self.omega
            self._start()
            bb = 0.0
            rr = 0.0
            self._pivots(m, w)
            for i in range(m):
                ri = self.b[i] - self._apply(i, self.x)
                bb += self.b[i] * self.b[i]
                rr += ri * ri
                self.q[i] = ri
            tol2 = self.tol * self.tol * bb
            if bb == 0.0:
                for i in range(m):
                    self.x[i] = 0.0
                self.done[None] = 1
            elif rr <= tol2:
                self.done[None] = 1
            # r^ = (D/w + L)^-1 r ; z = (D/w) r^ ; p = z
            rz = 0.0
            for i in range(m):
                rh = (self.q[i] - self._lower_dot(i, self.r)) * self.dinv[i]
                self.r[i] = rh
                self.z[i] = self._scale(i, rh, w)
                self.p[i] = self.z[i]
                rz += rh * self.z[i]
            beta = 0.0
            it = 0
            while self.done[None] == 0:
                # t = (D/w + U)^-1 p, with p = z + beta p folded in (row m-1 first)
                for k in range(m):
                    i = m - 1 - k
                    pi = self.z[i] + beta * self.p[i]
                    self.p[i] = pi
                    self.t[i] = (pi - self._upper_dot(i, self.t)) * self.dinv[i]
                # y = (D/w + L)^-1 (p + (D - 2D/w) t); q = t + y; pq = p.q
                pq = 0.0
                for i in range(m):
                    di = self.diag[i]
                    c = 0.0
                    if ti.static(self.dilu):
                        c = self.cdg[i]
                    else:
                        c = di - 2.0 * di / w
                    yi = (self.p[i] + c * self.t[i] - self._lower_dot(i, self.y)) * self.dinv[i]
                    self.y[i] = yi
                    pq += self.p[i] * (self.t[i] + yi)
                alpha = 0.0
                if pq > 0.0:
                    alpha = rz / pq
                rznew = 0.0
                for i in range(m):
                    self.x[i] += alpha * self.t[i]
                    rh = self.r[i] - alpha * (self.t[i] + self.y[i])
                    self.r[i] = rh
                    self.z[i] = self._scale(i, rh, w)
                    rznew += rh * self.z[i]
                beta = 0.0
                if rz > 0.0:
                    beta = rznew / rz
                rz = rznew
                it += 1
                if pq <= 0.0 or it >= self.max_iter:
                    self.done[None] = 1
                elif it % self.check_every == 0:
                    if self._true_rr(m, w) <= tol2:
                        self.done[None] = 1
            self.iters[None] = it
            res = 0.0
            if bb > 0.0:
                res = ti.sqrt(self._true_rr(m, w) / bb)
            self.residual[None] = res

    # ------------------------------------------------------------------ parallel
    @ti.kernel
    def _init_parallel(self):
        self._start()
        for i in range(self.nrows[None]):
            self._init_row(i)
        self._finish_init()
        if self.s[BB] == 0.0:
            for i in range(self.nrows[None]):
                self.x[i] = 0.0

    @ti.kernel
    def _iterate_parallel(self):
        for _ in ti.static(range(self.check_every)):
            if self.done[None] == 0:
                self.s[PQ] = 0.0
            for i in range(self.nrows[None]):
                if self.done[None] == 0:
                    self._q_row(i)
            if self.done[None] == 0:
                self._alpha()
            for i in range(self.nrows[None]):
                if self.done[None] == 0:
                    self._update_row(i, self.s[ALPHA])
            if self.done[None] == 0:
                self._beta()
            for i in range(self.nrows[None]):
                if self.done[None] == 0:
                    self.p[i] = self.z[i] + self.s[BETA] * self.p[i]
        self._finish()

    # ------------------------------------------------------------------ multigrid-preconditioned
    # One code for both modes: each piece is a sequence of loops, parallel where the kernel calls it
    # at its top level, sequential inside the serial kernel's single task. The sums are taken by
    # blocks of REDUCE_BLOCK rows in a fixed order, so the answer is the same bit for bit on any
    # number of threads.
    @ti.func
    def _reduce(self, term: ti.template(), slot: ti.template()):
        """s[slot] = the sum over the rows of term(i) (which may also update row i)."""
        m = self.nrows[None] * self._live()
        for blk in range((m + REDUCE_BLOCK - 1) // REDUCE_BLOCK):
            acc = 0.0
            for i in range(blk * REDUCE_BLOCK, ti.min(m, (blk + 1) * REDUCE_BLOCK)):
                acc += term(i)
            self.part[blk] = acc
        for _ in range(self._live()):
            tot = 0.0
            for blk in range((self.nrows[None] + REDUCE_BLOCK - 1) // REDUCE_BLOCK):
                tot += self.part[blk]
            self.s[slot] = tot

    @ti.func
    def _live(self):
        """1 while the CG goes on, 0 once it has stopped: the iteration's loops run this many times
        (over their rows), so launches past convergence do nothing and the host may queue several."""
        return 1 - self.done[None]

    @ti.func
    def _mg_residual(self, i):
        self.r[i] = self.b[i] - self._apply(i, self.x)
        self.p[i] = 0.0
        return self.r[i] * self.r[i]

    @ti.func
    def _mg_bb(self, i):
        return self.b[i] * self.b[i]

    @ti.func
    def _mg_rz(self, i):
        return self.r[i] * self.z[i]

    @ti.func
    def _mg_pq(self, i):
        self.q[i] = self._apply(i, self.p)
        return self.p[i] * self.q[i]

    @ti.func
    def _mg_update(self, i):
        a = self.s[ALPHA]
        self.x[i] += a * self.p[i]
        self.r[i] -= a * self.q[i]
        return self.r[i] * self.r[i]

    @ti.func
    def _mg_init(self):
        """The coarse levels of the loaded matrix, r = b - A x, and the test for convergence."""
        self._start()
        self.mg.setup(self, ti.static(self.serial))
        self._reduce(self._mg_residual, RR)
        self._reduce(self._mg_bb, BB)
        for _ in range(1):
            self._finish_init()
            self.s[RZ] = 0.0
        for i in range(self.nrows[None]):
            if self.s[BB] == 0.0:
                self.x[i] = 0.0

    @ti.func
    def _mg_iteration(self):
        """One CG iteration from a residual that has not converged: z = M r (the cycle), the new
        direction (beta = 0 on the first), then the step along it and the test for convergence."""
        self.mg.apply(self, self.r, self.z, ti.static(self.serial))
        self._reduce(self._mg_rz, RZNEW)
        for _ in range(self._live()):
            bt = 0.0
            if self.s[RZ] > 0.0:
                bt = self.s[RZNEW] / self.s[RZ]
            self.s[BETA] = bt
            self.s[RZ] = self.s[RZNEW]
        for i in range(self.nrows[None] * self._live()):
            self.p[i] = self.z[i] + self.s[BETA] * self.p[i]
        self._reduce(self._mg_pq, PQ)
        for _ in range(self._live()):
            self._alpha()
        self._reduce(self._mg_update, RR)
        for _ in range(self._live()):
            self.iters[None] += 1
            if self.s[RR] <= self.s[TOL2] or self.iters[None] >= self.max_iter or self.s[PQ] <= 0.0:
                self.done[None] = 1

    @ti.kernel
    def _solve_mg(self):
        ti.loop_config(serialize=True)
        for _ in range(1):
            self._mg_init()
            while self.done[None] == 0:
                self._mg_iteration()
            self._finish()

    @ti.kernel
    def _mg_init_parallel(self):
        self._mg_init()

    @ti.kernel
    def _mg_iterate_parallel(self):
        self._mg_iteration()

    @ti.kernel
    def _finish_parallel(self):
        self._finish()

    @ti.kernel
    def _apply_mg(self):
        """z = M r alone (tests): the multigrid preconditioner of the loaded matrix."""
        ti.loop_config(serialize=True)
        for _ in range(1):
            self.done[None] = 0
            self.mg.setup(self, True)
            self.mg.apply(self, self.r, self.z, True)

    def solve(self, slot=0):
        """Solve A x = b from the current x (warm start). Returns (iterations, residual, converged).
        ``slot`` names the kind of solve (a step's first solve, its re-solve), whose last iteration
        count sizes the parallel mode's first batch of launches."""
        self.flag_reads = 0
        if self.has_mg and self.serial:
            self._solve_mg()
        elif self.has_mg:
            self._mg_init_parallel()
            self._launch_until_done(self._mg_iterate_parallel, 1, slot)
            self._finish_parallel()
        elif self.ssor:
            self._solve_ssor()
        elif self.serial:
            self._solve_serial()
        else:
            self._init_parallel()
            self._launch_until_done(self._iterate_parallel, self.check_every, slot)
        return self.result(slot)

    def _launch_until_done(self, launch, per_launch, slot):
        """Parallel mode: queue the iteration kernel (per_launch iterations each) and read the stop
        flag first after as many iterations as the last solve of the same slot took less two
        (successive steps' counts differ by a few), then after every launch. A launch after the CG has stopped does
        nothing (``_live``), so the answer and the iteration count are those of a read after every
        launch. A launch that does nothing still costs its tasks' start-up (about a hundred a
        multigrid iteration), so the first batch stops short of the expected count rather than
        passing it."""
        n = max(1, (self.last_iters.get(slot, 0) - 2) // per_launch)
        while True:
            for _ in range(n):
                launch()
            self.flag_reads += 1
            if self.done[None] != 0:
                return
            n = 1

    def result(self, slot=0):
        """(iterations, residual, converged) of the last solve, remembered as slot's count."""
        it = int(self.iters[None])
        self.last_iters[slot] = it
        res = float(self.residual[None])
        return it, res, res <= self.tol

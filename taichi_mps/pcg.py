"""Jacobi-preconditioned conjugate gradient in Taichi for the sign-flipped PPE (SPEC §3.5).

The matrix is held row-wise: ``diag[r]`` and up to ``capacity`` off-diagonal entries
``(col[r, k], val[r, k])``; ``nrows`` rows are in use. Convergence: ||b - A x|| <= tol ||b||.

Two execution modes share the per-row code: *serial* runs the whole solve in one kernel
launch (fastest on the CPU for scenes of a few thousand unknowns, where each parallel task
costs more in thread wake-ups than its arithmetic), *parallel* launches one kernel per
``check_every`` iterations with the CG scalars kept in fields (GPUs, large scenes).
"""

import taichi as ti

RZ, RR, BB, PQ, ALPHA, BETA, RZNEW, TOL2 = range(8)


@ti.data_oriented
class PCG:
    def __init__(self, n_max, capacity, real, serial, tol, max_iter, check_every=4):
        self.n_max = int(n_max)
        self.capacity = int(capacity)
        self.serial = bool(serial)
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self.check_every = int(check_every)
        self.nrows = ti.field(ti.i32, ())
        self.col = ti.field(ti.i32, (n_max, capacity))
        self.val = ti.field(real, (n_max, capacity))
        self.nnz = ti.field(ti.i32, n_max)
        self.diag = ti.field(real, n_max)
        self.b = ti.field(real, n_max)
        self.x = ti.field(real, n_max)
        self.r = ti.field(real, n_max)
        self.z = ti.field(real, n_max)
        self.p = ti.field(real, n_max)
        self.q = ti.field(real, n_max)
        self.s = ti.field(real, 8)
        self.iters = ti.field(ti.i32, ())
        self.done = ti.field(ti.i32, ())
        self.residual = ti.field(real, ())

    # ------------------------------------------------------------------ per-row pieces
    @ti.func
    def _apply(self, i, v: ti.template()):
        """(A v)_i."""
        acc = self.diag[i] * v[i]
        for k in range(self.nnz[i]):
            acc += self.val[i, k] * v[self.col[i, k]]
        return acc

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

    def solve(self):
        """Solve A x = b from the current x (warm start). Returns (iterations, residual, converged)."""
        if self.serial:
            self._solve_serial()
        else:
            self._init_parallel()
            while self.done[None] == 0:
                self._iterate_parallel()
        return self.result()

    def result(self):
        it = int(self.iters[None])
        res = float(self.residual[None])
        return it, res, res <= self.tol

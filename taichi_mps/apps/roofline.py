"""`taichi-mps bench CASE --roofline`: how close each stage of a step comes to the memory bandwidth.

Two parts:

- **The ceilings.** A STREAM-like copy ``b[i] = a[i]`` in a Taichi kernel of the solver's precision,
  timed as a serial loop (one thread: what the serial stages can reach) and as a parallel loop (every
  thread), on arrays that fit the last-level cache and on arrays far larger than it (main memory).
  The bandwidth counts the bytes read and written, 2 x the array, as STREAM's copy does.
- **The traffic of each stage,** from a model of its compulsory bytes: every particle or row array
  a stage reads or writes counted once per pass over it, the neighbour list by the entries in use,
  the PPE matrix by its stored entries, the solve by its passes per CG iteration (``solve_bytes``).
  Neighbours' values gathered in the pair loops are not counted again; they hit the cache when the
  particles are sorted. So the traffic is a lower bound on what a stage moves, and the achieved
  bandwidth bytes / time is a lower bound too.

The fraction of the ceiling a stage reaches tells whether it is memory-bound (near 1) or bound by
something else: arithmetic, latency of the gathers, or kernel launches (far below).
"""
import time

import numpy as np

from taichi_mps.core.kinds import FLUID

I32 = 4


def _copy_kernels():
    import taichi as ti

    @ti.kernel
    def copy_serial(a: ti.template(), b: ti.template()):
        ti.loop_config(serialize=True)
        for i in range(a.shape[0]):
            b[i] = a[i]

    @ti.kernel
    def copy_parallel(a: ti.template(), b: ti.template()):
        for i in range(a.shape[0]):
            b[i] = a[i]

    return copy_serial, copy_parallel


def stream_copy(n_bytes, real_bytes=8, repeats=7):
    """Median bandwidth [B/s] of b[i] = a[i] over two arrays of n_bytes each: dict serial / parallel.
    The first call of each kernel (its compile) is not timed."""
    import taichi as ti
    real = ti.f64 if real_bytes == 8 else ti.f32
    n = max(1, int(n_bytes) // real_bytes)
    a = ti.field(real, n)
    b = ti.field(real, n)
    a.fill(1.0)
    out = {}
    for name, kern in zip(("serial", "parallel"), _copy_kernels()):
        kern(a, b)
        ti.sync()
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            kern(a, b)
            ti.sync()
            times.append(time.perf_counter() - t0)
        out[name] = 2.0 * n * real_bytes / float(np.median(times))
    return out


def ceilings(real_bytes=8, cache_bytes=4 << 20, memory_bytes=256 << 20, repeats=7):
    """The copy bandwidths [B/s]: {'cache': {serial, parallel}, 'memory': {serial, parallel}} with
    the array sizes used."""
    return dict(cache=stream_copy(cache_bytes, real_bytes, repeats),
                memory=stream_copy(memory_bytes, real_bytes, max(3, repeats // 2)),
                cache_array_bytes=int(cache_bytes), memory_array_bytes=int(memory_bytes))


def sizes(solver):
    """The counts the traffic model needs, read off the solver after a step: particles N, active
    neighbour-list entries E, PPE rows and stored off-diagonal entries, grid cells."""
    active = solver.active.to_numpy() != 0
    count = solver.grid.count.to_numpy()
    fluid = active & (solver.kind.to_numpy() == FLUID)
    wet = active & (solver.grid.wet.to_numpy() != 0)
    pcg = solver.pcg
    rows = int(pcg.nrows[None])
    nlo = pcg.nlo.to_numpy()[:rows]
    span = pcg.uend.to_numpy()[:rows] - pcg.ubeg.to_numpy()[:rows]
    row_parts = solver.part_of.to_numpy()[:rows]
    return dict(n=int(solver.n), entries=int(count[active].sum()), entries_fluid=int(count[fluid].sum()),
                entries_wet=int(count[wet].sum()), entries_rows=int(count[row_parts].sum()), rows=rows,
                nnz=int(nlo.sum() + span.sum()), cells=int(solver.grid.n_cells), dim=int(solver.dim))


def solve_bytes(s, real_bytes, preconditioner, check_every=4, mg=None):
    """Bytes per CG iteration of the PPE solve (``sizes`` dict s), from the loops of ``core/pcg.py``:
    the matrix (value + column) and its row pointers once per pass over it (``matrix_pass``), and
    each row vector per pass. SSOR (Eisenstat's form): one backward sweep over the upper part and
    one forward sweep over the lower part (one whole matrix), 18 vector passes, and every
    ``check_every`` iterations the true residual (the lower part and 3 vectors); Jacobi: one
    product, 12 vector passes; the multigrid: the CG's product and 14 vector passes, plus its cycle
    (``mg_cycle_bytes``)."""
    R, rows, nnz = real_bytes, s["rows"], s["nnz"]
    if preconditioner in ("ssor", "dilu"):     # D-ILU: SSOR's sweeps, its pivots once a solve (stage_bytes)
        return matrix_pass(s, R) + 18 * rows * R + (matrix_pass(s, R, 0.5) + 3 * rows * R) / check_every
    if preconditioner == "jacobi":
        return matrix_pass(s, R) + 12 * rows * R
    return matrix_pass(s, R) + 14 * rows * R + (mg_cycle_bytes(mg, s, R) if mg is not None else 0.0)


def matrix_pass(s, R, part=1.0):
    """Bytes of one pass over the PPE matrix's entries (value and column), its diagonal and its row
    pointers: ``part`` = 1 for a product (both triangles: beg, nlo, ubeg, uend), 0.5 for one
    triangle (two pointers)."""
    return part * s["nnz"] * (R + I32) + s["rows"] * (R + part * 4 * I32)


def mg_cycle_bytes(mg, s, R):
    """Bytes of one multigrid cycle, walking its schedule (``sched_full``): on the particle rows
    (level 0) the forward sweep from zero reads the lower triangle, the residual for the
    restriction the upper one, the backward sweep the whole matrix, each with 3 vectors, and a
    prolongation 2 vectors and the cell index; on a cell level a sweep or restriction reads the 3^D
    stencil and 3 vectors of its cells holding rows, a prolongation or a zeroing 2 or 1 vectors."""
    from taichi_mps.core.multigrid import POST, PRE, PROLONG, RESTRICT, ZERO
    rows = s["rows"]
    active = mg.cbeg.to_numpy()[:, mg.NC]
    total = 0.0
    for op, lev in mg.sched_full.to_numpy():
        if lev == 0:
            if op in (PRE, RESTRICT):
                total += matrix_pass(s, R, 0.5) + 3 * rows * R
            elif op == POST:
                total += matrix_pass(s, R) + 3 * rows * R
            else:
                total += rows * (2 * R + I32)
        else:
            cells = int(active[lev - 1])
            if op in (PRE, POST, RESTRICT):
                total += cells * (mg.S * R + 3 * R + I32)
            elif op == PROLONG:
                total += cells * 2 * R
            elif op == ZERO:
                total += cells * R
    return total


def stage_bytes(s, real_bytes, cg_iters, preconditioner, rebuild_share, check_every=4, mg=None):
    """Compulsory bytes per step of each timed stage (``sizes`` dict s), from the arrays its
    kernels in ``core/solver.py`` read and write; the neighbour list counts ``rebuild_share`` of a
    rebuild (the share of steps that rebuilt it)."""
    R, D, N, E = real_bytes, s["dim"], s["n"], s["entries"]
    rows, nnz = s["rows"], s["nnz"]
    vec = D * R
    lists = E * I32     # every particle's list (the build); the passes read only the lists of those they visit
    fluid_lists, wet_lists, row_lists = (s[k] * I32 for k in ("entries_fluid", "entries_wet", "entries_rows"))
    return {
        # read x, active, kind; write cell, count, sorted, x_ref; the cells' counts and starts; the list
        # and the cells near fluid, dilated axis by axis, and each particle's mark (NeighbourGrid.wet)
        "neighbours": rebuild_share * (N * (2 * vec + 7 * I32) + (3 + 2 * D) * s["cells"] * I32 + lists),
        # viscosity pass: active, kind, v, x, the list; write u*; move pass: active, kind, x (rw), u*
        "predictor": N * (4 * I32 + 6 * vec) + fluid_lists,
        # read active, kind, x, u*, the lists of the particles near fluid (NeighbourGrid.wet); write surf,
        # cav, row room, fluid count, n, |F|, div
        "density_surface": N * (7 * I32 + 2 * vec + 3 * R) + wet_lists,
        # flags and numbering over the particles, then per row: the list, x, n, div, P, P_th and the
        # neighbours' flags; write the matrix entries, row pointers, diagonal, right-hand side, guess
        "ppe_assemble": N * (11 * I32 + vec + 4 * R) + row_lists + rows * (5 * I32 + 3 * R) + nnz * (R + I32),
        # the CG iterations, its start (one residual) and the scatter of P to the particles
        "ppe_solve": cg_iters * solve_bytes(s, R, preconditioner, check_every, mg)
        + (matrix_pass(s, R) + 4 * rows * R) + N * (I32 + R)
        + (matrix_pass(s, R) + 3 * rows * R if preconditioner == "dilu" else 0.0),
        # gradient pass: active, kind, x, u*, P, the list; write v, x; then the checks and measures
        "corrector": N * (2 * I32 + 4 * vec + R) + fluid_lists + N * (2 * I32 + 2 * vec + 2 * R),
    }


def roofline(case, steps=60, warmup=20, threads=None):
    """Time the stages of `steps - warmup` steps (synchronised per stage) after `warmup` steps, and
    compare each with the copy ceilings. Returns a dict (see ``print_roofline``)."""
    import taichi as ti
    from taichi_mps.core.solver import MPSSolver
    solver = MPSSolver(case)
    for _ in range(max(1, warmup)):
        solver.step()
    ti.sync()
    builds = [0]
    build = solver.grid.build

    def counted(*a, **k):
        builds[0] += 1
        return build(*a, **k)
    solver.grid.build = counted
    solver.stage_times = {k: 0.0 for k in solver.stage_times}
    n_steps = max(1, steps - warmup)
    iters, totals, samples = [], [], []
    for _ in range(n_steps):
        t0 = time.perf_counter()
        o = solver.step(profile=True)
        totals.append(time.perf_counter() - t0)
        iters.append(o["cg_iters"])
        samples.append(sizes(solver))
    solver.grid.build = build
    R = 8 if case.solver.precision == "f64" else 4
    s = {k: (float(np.mean([q[k] for q in samples])) if k not in ("dim",) else samples[0][k]) for k in samples[0]}
    pre = solver.pcg.preconditioner
    traffic = stage_bytes(s, R, float(np.mean(iters)), pre, builds[0] / n_steps, solver.pcg.check_every,
                          solver.pcg.mg if pre == "mg" else None)
    ms = {k: 1e3 * v / n_steps for k, v in solver.stage_times.items()}
    ceil = ceilings(R)
    serial = solver.serial
    stages = []
    for k, b in traffic.items():
        t = ms.get(k, 0.0) / 1e3
        bw = b / t if t > 0 else 0.0
        loops = "serial" if (solver.serial_cg if k == "ppe_solve" else serial) else "parallel"
        stages.append(dict(stage=k, ms=1e3 * t, bytes=b, bandwidth=bw, loops=loops,
                           of_cache=bw / ceil["cache"][loops], of_memory=bw / ceil["memory"][loops]))
    particle_bytes = sum(q["bytes"] for q in stages if q["stage"] != "ppe_solve")
    return dict(case=case.name, n=int(s["n"]), rows=s["rows"], nnz=s["nnz"], entries=s["entries"],
                precision=case.solver.precision, preconditioner=pre, threads=threads,
                cg_iters_per_step=float(np.mean(iters)), rebuild_share=builds[0] / n_steps,
                median_ms_per_step=1e3 * float(np.median(totals)), ceilings=ceil, stages=stages,
                step_bytes=float(sum(traffic.values())), particle_stage_bytes=particle_bytes)


def print_roofline(r):
    c = r["ceilings"]
    gb = 1e-9
    print(f"{r['case']}: {r['n']} particles, {r['rows']:.0f} PPE rows, {r['nnz']:.0f} off-diagonal entries, "
          f"{r['precision']}, {r['preconditioner']}, threads {r['threads'] or 'default'}")
    print(f"  copy bandwidth, {c['cache_array_bytes'] >> 20} MiB arrays (cache): serial {c['cache']['serial'] * gb:.1f} GB/s, "
          f"parallel {c['cache']['parallel'] * gb:.1f} GB/s")
    print(f"  copy bandwidth, {c['memory_array_bytes'] >> 20} MiB arrays (memory): serial {c['memory']['serial'] * gb:.1f} GB/s, "
          f"parallel {c['memory']['parallel'] * gb:.1f} GB/s")
    print(f"  step: {r['median_ms_per_step']:.2f} ms (median, synchronised per stage), {r['step_bytes'] / 1e6:.2f} MB of "
          f"compulsory traffic; CG {r['cg_iters_per_step']:.1f} iterations; list rebuilt in "
          f"{100 * r['rebuild_share']:.0f} % of steps")
    print(f"  {'stage':16s} {'loops':8s} {'ms':>8s} {'MB':>8s} {'GB/s':>7s} {'of cache':>9s} {'of memory':>10s}")
    for q in r["stages"]:
        print(f"  {q['stage']:16s} {q['loops']:8s} {q['ms']:8.3f} {q['bytes'] / 1e6:8.3f} {q['bandwidth'] * gb:7.2f} "
              f"{100 * q['of_cache']:8.1f}% {100 * q['of_memory']:9.1f}%")

"""`taichi-mps bench`: time steps of a case without output (median ms per step, per stage)."""
import time

import numpy as np
import taichi as ti

from .solver import MPSSolver


def bench(case, steps=1100, warmup=100, threads=None):
    """Run `warmup` steps, then time steps warmup+1..steps one by one."""
    t0 = time.perf_counter()
    solver = MPSSolver(case)
    solver.step()
    ti.sync()
    first = time.perf_counter() - t0
    for _ in range(max(0, warmup - 1)):
        solver.step()
    ti.sync()
    per_step, iters = [], []
    for _ in range(max(1, steps - warmup)):
        a = time.perf_counter()
        o = solver.step()
        per_step.append(time.perf_counter() - a)
        iters.append(o["cg_iters"])
    # stage split from a separate, synchronised pass (profiling adds a sync per stage)
    solver.stage_times = {k: 0.0 for k in solver.stage_times}
    n_prof = min(100, len(per_step))
    for _ in range(n_prof):
        solver.step(profile=True)
    stages = {k: 1e3 * v / n_prof for k, v in solver.stage_times.items()}
    c = solver.counts()
    med = float(np.median(per_step))
    return dict(case=case.name, n_total=c["n_total"], n_fluid=c["n_fluid"], threads=threads,
                precision=case.solver.precision, cg_tol=case.solver.cg_tol,
                serial_loops=solver.serial, serial_cg=solver.serial_cg, preconditioner=solver.pcg.preconditioner, measured_steps=len(per_step), first_step_s=first,
                median_ms_per_step=1e3 * med, mean_ms_per_step=1e3 * float(np.mean(per_step)),
                us_per_particle_step=1e6 * med / c["n_total"],
                cg_iters_per_step=float(np.mean(iters)), stage_ms=stages)


def print_bench(r):
    print(f"{r['case']}: {r['n_total']} particles ({r['n_fluid']} fluid), {r['precision']}, "
          f"CG tol {r['cg_tol']:g}, threads {r['threads'] or 'default'}")
    print(f"  first step (compile) {r['first_step_s']:.2f} s; {r['measured_steps']} steps measured")
    print(f"  median {r['median_ms_per_step']:.2f} ms/step, {r['us_per_particle_step']:.3f} us/particle-step, "
          f"CG {r['cg_iters_per_step']:.1f} iterations/step")
    for k, v in r["stage_ms"].items():
        print(f"    {k:16s} {v:8.3f} ms")

"""`taichi-mps bench`: time steps of a case without output (median ms per step, per stage), and
`taichi-mps bench --suite`: the benchmark suite, each configuration in its own process."""
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from taichi_mps.case import F32_MIN_TOL, Solver
from taichi_mps.apps.jobs import python_command, run_captured

# the suite: (name, case file under the cases directory, overrides, warm-up steps, measured steps)
SUITE = [
    ("gradual_2d_l0.002", "gradual_dam_2d.toml", [], 100, 400),
    ("gradual_2d_l0.001", "gradual_dam_2d.toml", ["domain.l0=0.001"], 50, 200),
    ("gradual_2d_l0.0005", "gradual_dam_2d.toml", ["domain.l0=0.0005"], 20, 60),
    # the 3D case file's own settings are the quick-look ones (f32, tol 1e-4): here f64 at the 2D default tol
    ("gradual_3d_l0.004", "gradual_dam_3d.toml", [f"solver.cg_tol={Solver().cg_tol:g}"], 5, 20),
]


def process_age_s():
    """Seconds since this process started (Linux /proc), or None where that is not available."""
    try:
        start = int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19])
        uptime = float(Path("/proc/uptime").read_text().split()[0])
        return uptime - start / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def peak_rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def bench(case, steps=1100, warmup=100, threads=None):
    """Build the solver and run one step (compile), then `warmup - 1` steps, then time steps
    warmup+1..steps one by one; the stage split comes from a separate synchronised pass."""
    import taichi as ti
    from taichi_mps.core.solver import MPSSolver
    t0 = time.perf_counter()
    solver = MPSSolver(case)
    built = time.perf_counter() - t0
    solver.step()
    ti.sync()
    first = time.perf_counter() - t0
    startup = process_age_s()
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
                serial_loops=solver.serial, serial_cg=solver.serial_cg, preconditioner=solver.pcg.preconditioner,
                measured_steps=len(per_step), setup_s=built, first_step_s=first,
                compile_s=max(0.0, first - built - med), startup_s=startup, t_end=solver.t,
                median_ms_per_step=1e3 * med, mean_ms_per_step=1e3 * float(np.mean(per_step)),
                us_per_particle_step=1e6 * med / c["n_total"],
                cg_iters_per_step=float(np.mean(iters)), stage_ms=stages, peak_rss_mb=peak_rss_mb())


def print_bench(r):
    print(f"{r['case']}: {r['n_total']} particles ({r['n_fluid']} fluid), {r['precision']}, "
          f"CG tol {r['cg_tol']:g} ({r['preconditioner']}), threads {r['threads'] or 'default'}")
    print(f"  first step {r['first_step_s']:.2f} s (compile {r['compile_s']:.2f} s); "
          f"{r['measured_steps']} steps measured, to t = {r['t_end']:.4f} s; peak memory {r['peak_rss_mb']:.0f} MB")
    print(f"  median {r['median_ms_per_step']:.2f} ms/step, {r['us_per_particle_step']:.3f} us/particle-step, "
          f"CG {r['cg_iters_per_step']:.1f} iterations/step")
    for k, v in r["stage_ms"].items():
        print(f"    {k:16s} {v:8.3f} ms")


# ---------------------------------------------------------------------------------- the suite
def _child(case_path, sets, warmup, steps, threads, arch, json_path, env=None):
    cmd = python_command("bench", case_path, "--arch", arch, "--warmup", warmup, "--steps", warmup + steps,
                         "--json", json_path, "--force")     # one scratch file for every configuration
    if threads:
        cmd += ["--threads", str(threads)]
    for s in sets:
        cmd += ["--set", s]
    p = run_captured(cmd, env=env)
    if p.returncode != 0:
        tail = (p.stderr or p.stdout).strip().splitlines()[-3:]
        raise RuntimeError(f"{' '.join(cmd)} exited with {p.returncode}: {' / '.join(tail)}")
    return json.loads(Path(json_path).read_text())


def configurations(arch):
    """(threads, precision, preconditioner) triples: 1 and 2 threads on the CPU with its default
    preconditioner, and in f64 with the modified incomplete factorisation beside it; on a GPU the
    device's own threads, with Jacobi and with the multigrid."""
    if arch == "cpu":
        return [(t, p, None) for p in ("f64", "f32") for t in (1, 2)] + [(t, "f64", "dilu") for t in (1, 2)]
    return [(None, p, pre) for p in ("f64", "f32") for pre in ("jacobi", "mg")]


def run_suite(cases_dir, arch="cpu", out_json=None, only=None, log=print):
    from taichi_mps.case import load_case
    from taichi_mps.case import parse_overrides
    cases_dir = Path(cases_dir)
    results = dict(arch=arch, python=sys.version.split()[0], started=time.strftime("%Y-%m-%d %H:%M:%S"),
                   runs=[], startup={})
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name, fname, sets, warmup, steps in SUITE:
            if only and name not in only:
                continue
            path = cases_dir / fname
            base = load_case(path, parse_overrides(sets))
            for threads, prec, pre in configurations(arch):
                extra = [f"solver.precision={prec}"] + ([f'solver.preconditioner="{pre}"'] if pre else [])
                if prec == "f32" and base.solver.cg_tol < F32_MIN_TOL:
                    extra.append(f"solver.cg_tol={F32_MIN_TOL:g}")
                log(f"bench {name} {prec} {pre or 'default'} threads={threads or 'default'} ...")
                r = _child(path, sets + extra, warmup, steps, threads, arch, tmp / "r.json")
                r.update(name=name, overrides=sets + extra)
                results["runs"].append(r)
                log(f"  {r['median_ms_per_step']:.2f} ms/step, {r['us_per_particle_step']:.3f} us/particle-step, "
                    f"CG {r['cg_iters_per_step']:.1f}, compile {r['compile_s']:.1f} s, {r['peak_rss_mb']:.0f} MB")
        # start-up of a 2D run with a cold and then a warm compile cache (a fresh cache directory)
        if not only or SUITE[0][0] in only:
            env = dict(os.environ, TI_OFFLINE_CACHE_FILE_PATH=str(tmp / "ticache"))
            name, fname, sets = SUITE[0][:3]
            for label in ("cold", "warm"):
                r = _child(cases_dir / fname, sets, 1, 1, 1 if arch == "cpu" else None, arch, tmp / "s.json", env)
                results["startup"][label] = dict(startup_s=r["startup_s"], first_step_s=r["first_step_s"],
                                                 compile_s=r["compile_s"])
                log(f"start-up, {label} cache: {r['startup_s']:.2f} s to the end of the first step "
                    f"(compile {r['compile_s']:.2f} s)")
    results["speedup_1_to_2_threads"] = speedups(results["runs"])
    if out_json:
        from taichi_mps.io.files import atomic_write_text
        atomic_write_text(Path(out_json), json.dumps(results, indent=2))
        write_suite_md(results, Path(out_json).with_suffix(".md"), Path(out_json))
    return results


def write_suite_md(results, path, json_path):
    """The suite's table as Markdown next to its JSON."""
    from taichi_mps.io.files import atomic_write_text
    atomic_write_text(path, f"# Benchmark suite ({results['arch']})\n\nMade by `taichi-mps bench --suite --arch "
                            f"{results['arch']} --json {json_path} --force` on {results['started']}, Python "
                            f"{results['python']}. Stage times in ms per step; each configuration ran in its "
                            f"own process after its warm-up.\n\n{suite_table(results)}\n")


def speedups(runs):
    out = {}
    for r in runs:
        if r["threads"] == 2:
            one = [q for q in runs if q["name"] == r["name"] and q["precision"] == r["precision"] and q["threads"] == 1
                   and q.get("preconditioner") == r.get("preconditioner")]
            if one:
                out[f"{r['name']} {r['precision']}{_asked(r)}"] = one[0]["median_ms_per_step"] / r["median_ms_per_step"]
    return out


def _asked(r):
    """' NAME' where the run set its preconditioner (beside the default's run), else ''."""
    for o in r.get("overrides", []):
        if o.startswith("solver.preconditioner="):
            return " " + o.split("=", 1)[1].strip('"')
    return ""


def suite_table(results):
    """The suite as a Markdown table (and the start-up lines)."""
    from taichi_mps.core.solver import TIMED_STAGES
    stages = [k for k in TIMED_STAGES if k != "probes"]
    head = ("| case | particles | precision | threads | ms/step | us/particle-step | CG it/step | "
            + " | ".join(stages) + " | peak MB | compile s |")
    lines = [head, "|" + "---|" * (9 + len(stages))]
    for r in results["runs"]:
        st = " | ".join(f"{r['stage_ms'].get(k, 0.0):.2f}" for k in stages)
        pre = f", {r['preconditioner']}" if r.get("preconditioner") else ""
        lines.append(f"| {r['name']} | {r['n_total']} | {r['precision']} (tol {r['cg_tol']:g}{pre}) | "
                     f"{r['threads'] or '-'} | {r['median_ms_per_step']:.2f} | {r['us_per_particle_step']:.3f} | "
                     f"{r['cg_iters_per_step']:.1f} | {st} | {r['peak_rss_mb']:.0f} | {r['compile_s']:.1f} |")
    lines.append("")
    for label, s in results.get("startup", {}).items():
        lines.append(f"- start-up with a {label} compile cache: {s['startup_s']:.2f} s to the end of the first step "
                     f"(compile {s['compile_s']:.2f} s)")
    for k, v in results.get("speedup_1_to_2_threads", {}).items():
        lines.append(f"- speed-up from 1 to 2 threads, {k}: {v:.2f}x")
    return "\n".join(lines)

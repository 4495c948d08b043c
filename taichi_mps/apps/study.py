"""`taichi-mps study accuracy`: error against run time over resolution, CG tolerance and precision.

Every configuration runs in its own process (Taichi is initialised once per process) and writes
its result as one JSON file under the runs directory; a rerun skips the configurations already
done, so an interrupted study resumes. The measured scenes:

- the instantaneous dam break (``cases/dam_break_2d.toml``, adaptive dt): the surge front at the
  Martin & Moyce times (1.2 <= Z <= 3.5) against Martin & Moyce and against the original MPS
  curve (Koshizuka & Oka 1996), and the residual height against Martin & Moyce (tau <= 2);
- the still tank (``cases/hydrostatic_2d.toml``) to ``HYDRO_END`` s: the floor probe's mean
  pressure over the last 0.2 s against rho g H, and its standard deviation there (noise).
"""
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from taichi_mps.case import F32_MIN_TOL, Solver
from taichi_mps.apps.jobs import each_completed, run_logged
from taichi_mps.io.files import load_summary

L0S = (0.008, 0.004, 0.002, 0.001)
TOLS = (1e-4, 1e-6, 1e-8)
PRECISIONS = ("f64", "f32")
HYDRO_END = 0.3              # [s] the still tank's duration in the study (the PPE sets the hydrostatic field at once)
NOISE_WINDOW = 0.2           # [s] mean and noise of the floor pressure over the run's last 0.2 s
SCENES = {"dam_break": "dam_break_2d.toml", "hydrostatic": "hydrostatic_2d.toml"}


def configurations(l0s=L0S, tols=TOLS, precisions=PRECISIONS):
    """(scene, l0, precision, tol) of the study; f32 only with tol >= 1e-6."""
    out = []
    for scene in SCENES:
        for l0 in l0s:
            for prec in precisions:
                for tol in tols:
                    if prec == "f32" and tol < F32_MIN_TOL:
                        continue
                    out.append((scene, l0, prec, tol))
    return out


def config_name(scene, l0, prec, tol):
    return f"{scene}_l0={l0:g}_{prec}_tol={tol:g}"


# ---------------------------------------------------------------------------------- one configuration
def measure_dam_break(case, data):
    import taichi as ti
    from taichi_mps.analysis.measures import dam_break_validation
    from taichi_mps.core.solver import MPSSolver
    t0 = time.perf_counter()
    s = MPSSolver(case)
    s.step()
    ti.sync()
    first = time.perf_counter() - t0
    s.adapt_dt(s.last)
    t1 = time.perf_counter()
    res = dam_break_validation(s, data, a=case.water[0].max[0] - case.water[0].min[0])
    loop = time.perf_counter() - t1
    f = np.array([r[:2] + r[4:] for r in res["front"]])      # T, Z, Z_mm, Z_ko, Z_mps
    h = np.array(res["height"])                               # tau, H, H_mm
    e_mm = np.abs(f[:, 1] - f[:, 2]) / f[:, 2]
    e_mps = np.abs(f[:, 1] - f[:, 4]) / f[:, 4]
    e_h = np.abs(h[:, 1] - h[:, 2]) / h[:, 2]
    return dict(first_step_s=first, loop_s=loop, steps=s.steps, n_total=s.n, t_end=s.t,
                front_mm_mean=float(e_mm.mean()), front_mm_max=float(e_mm.max()),
                front_mps_mean=float(e_mps.mean()), front_mps_max=float(e_mps.max()),
                height_max=float(e_h.max()), front=f.tolist(), height=h.tolist())


def measure_hydrostatic(case, end):
    import taichi as ti
    from taichi_mps.core.solver import MPSSolver
    t0 = time.perf_counter()
    s = MPSSolver(case)
    o = s.step()
    ti.sync()
    first = time.perf_counter() - t0
    ts, ps = [o["t"]], [o["probe_p"][0]]
    t1 = time.perf_counter()
    while s.t < end - 1e-9:
        o = s.step()
        s.adapt_dt(o)
        ts.append(o["t"])
        ps.append(o["probe_p"][0])
    loop = time.perf_counter() - t1
    ts, ps = np.array(ts), np.array(ps)
    w = ts > end - NOISE_WINDOW
    depth = max(wb.max[1] for wb in case.water) - min(wb.min[1] for wb in case.water)
    ref = case.fluid.rho * case.fluid.gravity * depth
    umax = s.last["umax"]
    return dict(first_step_s=first, loop_s=loop, steps=s.steps, n_total=s.n, t_end=s.t,
                floor_p_mean=float(ps[w].mean()), floor_p_ref=ref,
                floor_p_err=float(abs(ps[w].mean() - ref) / ref), p_noise=float(ps[w].std()), umax_end=umax)


def run_config(spec):
    """In a fresh process: initialise Taichi, run one configuration, return its result dict."""
    from taichi_mps.core.backend import init_taichi
    from taichi_mps.case import load_case
    from taichi_mps.analysis.measures import load_validation
    from taichi_mps.core.solver import SimulationError
    scene, l0, prec, tol = spec["scene"], spec["l0"], spec["precision"], spec["tol"]
    init_taichi("cpu", spec.get("threads", 1), prec)
    ov = {"domain.l0": l0, "solver.precision": prec, "solver.cg_tol": tol}
    if scene == "dam_break":
        ov["time.adaptive"] = True
    else:
        ov["time.end_time"] = HYDRO_END
    case = load_case(Path(spec["cases"]) / SCENES[scene], ov)
    out = dict(name=config_name(scene, l0, prec, tol), scene=scene, l0=l0, precision=prec, tol=tol,
               threads=spec.get("threads", 1), status="completed", message="")
    t0 = time.perf_counter()
    try:
        if scene == "dam_break":
            out.update(measure_dam_break(case, load_validation(spec["data"])))
        else:
            out.update(measure_hydrostatic(case, HYDRO_END))
    except SimulationError as e:
        out.update(status="stopped", message=str(e))
    out["wall_s"] = time.perf_counter() - t0
    return out


def _child(spec, runs_dir):
    """Run one configuration in a subprocess; its result lands in runs_dir/NAME.json."""
    name = config_name(spec["scene"], spec["l0"], spec["precision"], spec["tol"])
    path = Path(runs_dir) / f"{name}.json"
    log = Path(runs_dir) / f"{name}.log"
    rc = run_logged([sys.executable, "-m", "taichi_mps.apps.study", json.dumps(spec), path], log, header=False)
    if rc != 0 or not path.is_file():
        tail = [ln for ln in log.read_text().splitlines() if ln.strip()][-1:]
        return dict(name=name, status="failed", message=f"exit code {rc}: {' '.join(tail)}")
    return json.loads(path.read_text())


def run_accuracy(cases_dir, data_dir, runs_dir, out_dir, workers=1, configs=None, log=print):
    """Run every configuration not yet done (in `workers` processes at a time), then write the outputs."""
    runs_dir = Path(runs_dir)
    runs_dir.mkdir(parents=True, exist_ok=True)
    configs = configurations() if configs is None else configs
    todo = []
    for scene, l0, prec, tol in configs:
        if not (runs_dir / f"{config_name(scene, l0, prec, tol)}.json").is_file():
            todo.append(dict(scene=scene, l0=l0, precision=prec, tol=tol, threads=1,
                             cases=str(Path(cases_dir).resolve()), data=str(Path(data_dir).resolve())))
    log(f"accuracy study: {len(configs)} configurations, {len(todo)} to run, {workers} at a time")
    # coarse resolutions first, so an interrupted study has whole resolutions done; at each
    # resolution the dam breaks (shorter) before the still tanks
    todo.sort(key=lambda s: (-s["l0"], s["scene"] != "dam_break"))
    for _, r in each_completed(lambda s: _child(s, runs_dir), todo, workers=workers):
            log(f"  {r['name']}: {r['status']}" + (f" in {r['wall_s']:.0f} s" if "wall_s" in r else "")
                + (f" ({r['message']})" if r.get("message") else ""))
    results = [json.loads((runs_dir / f"{config_name(*c)}.json").read_text()) for c in configs
               if (runs_dir / f"{config_name(*c)}.json").is_file()]
    return write_accuracy(results, Path(out_dir), workers, runs_dir)


# ---------------------------------------------------------------------------------- outputs
CSV_COLUMNS = ["scene", "l0", "precision", "tol", "status", "n_total", "steps", "wall_s", "first_step_s",
               "loop_s", "front_mm_mean", "front_mm_max", "front_mps_mean", "front_mps_max", "height_max",
               "floor_p_err", "p_noise", "message"]


def _plain_log_ticks(ax):
    """Log axes labelled in plain numbers (0.02, 5, 20), at the decades and at 2 and 5 times them,
    instead of matplotlib's overlapping 2x10^0 labels."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter
    plain = FuncFormatter(lambda v, _: f"{v:g}")
    for axis, subs in ((ax.xaxis, (1.0, 2.0, 5.0)), (ax.yaxis, (1.0, 1.2, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0))):
        axis.set_major_locator(LogLocator(base=10, subs=subs))
        axis.set_major_formatter(plain)
        axis.set_minor_formatter(NullFormatter())


def pareto(times, errors):
    """Indices of the points no other point beats in both run time and error (sorted by time)."""
    idx = sorted(range(len(times)), key=lambda i: (times[i], errors[i]))
    front, best = [], math.inf
    for i in idx:
        if errors[i] < best:
            front.append(i)
            best = errors[i]
    return front


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.6g}"
    return "" if v is None else str(v)


def recommend(rows, err_key, ref_tol=1e-8):
    """For each l0: the fastest (precision, tol) whose error is within 10 % (relative) or 0.1
    percentage point of the f64 / 1e-8 run's at that l0. Returns {l0: row}."""
    out = {}
    for l0 in sorted({r["l0"] for r in rows}):
        at = [r for r in rows if r["l0"] == l0 and r["status"] == "completed"]
        ref = [r for r in at if r["precision"] == "f64" and r["tol"] == ref_tol]
        if not ref:
            continue
        e0 = ref[0][err_key]
        ok = [r for r in at if r[err_key] <= max(1.1 * e0, e0 + 1e-3)]
        out[l0] = min(ok, key=lambda r: r["loop_s"])
    return out


def _row_md(r):
    def pct(k, nd=1):
        v = r.get(k)
        return f"{100 * v:.{nd}f} %" if v is not None else "–"
    done = r["status"] == "completed"
    db = r["scene"] == "dam_break" and done
    hy = r["scene"] == "hydrostatic" and done
    cells = [r["scene"], f"{r['l0']:g}", r["precision"], f"{r['tol']:g}", str(r.get("n_total", "–")),
             f"{r['loop_s']:.1f}" if "loop_s" in r else "–",
             f"{r['first_step_s']:.1f}" if "first_step_s" in r else "–",
             f"{pct('front_mm_mean')} / {pct('front_mm_max')}" if db else "–",
             f"{pct('front_mps_mean')} / {pct('front_mps_max')}" if db else "–",
             pct("height_max") if db else "–",
             pct("floor_p_err", 2) if hy else "–",
             f"{r['p_noise']:.1f}" if hy else "–",
             r["status"] + (f": {r['message']}" if r.get("message") else "")]
    return "| " + " | ".join(cells) + " |"


def write_accuracy(results, out, workers, runs_dir="runs/accuracy"):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from taichi_mps.io.files import atomic_write_text
    out.mkdir(parents=True, exist_ok=True)
    rows = sorted(results, key=lambda r: (r["scene"], -r["l0"], r["precision"], -r["tol"]))
    body = [",".join(CSV_COLUMNS)] + [",".join(_fmt(r.get(k)).replace(",", ";") for k in CSV_COLUMNS) for r in rows]
    atomic_write_text(out / "accuracy.csv", "\n".join(body) + "\n")

    panels = [("dam_break", "front_mps_mean", "dam break: mean front error vs the original MPS curve"),
              ("dam_break", "front_mm_mean", "dam break: mean front error vs Martin & Moyce"),
              ("hydrostatic", "floor_p_err", "still tank: floor-pressure error vs rho g H")]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    colours = {0.008: "tab:blue", 0.004: "tab:green", 0.002: "tab:orange", 0.001: "tab:red"}
    markers = {("f64", 1e-4): "v", ("f64", 1e-6): "s", ("f64", 1e-8): "o", ("f32", 1e-4): "1", ("f32", 1e-6): "x"}
    for ax, (scene, key, title) in zip(axes, panels):
        pts = [r for r in rows if r["scene"] == scene and r["status"] == "completed" and r.get(key) is not None]
        for r in pts:
            ax.loglog(r["loop_s"], max(r[key], 1e-5), markers.get((r["precision"], r["tol"]), "o"),
                      color=colours.get(r["l0"], "k"), ms=7)
        if pts:
            fr = pareto([r["loop_s"] for r in pts], [max(r[key], 1e-5) for r in pts])
            ax.loglog([pts[i]["loop_s"] for i in fr], [max(pts[i][key], 1e-5) for i in fr], "k--", lw=1,
                      label="Pareto front")
        ax.set_xlabel("run time [s] (time stepping, 1 thread)")
        ax.set_ylabel("relative error")
        ax.set_title(title, fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        _plain_log_ticks(ax)
    from matplotlib.lines import Line2D
    handles = [Line2D([], [], color=c, marker="o", ls="", label=f"l0 = {l0:g}") for l0, c in colours.items()]
    handles += [Line2D([], [], color="k", marker=m, ls="", label=f"{p}, tol {t:g}") for (p, t), m in markers.items()]
    handles.append(Line2D([], [], color="k", ls="--", label="Pareto front"))
    fig.legend(handles=handles, loc="lower center", ncol=10, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    fig.savefig(out / "accuracy.png", dpi=90)
    plt.close(fig)

    L = ["# Accuracy against run time", "",
         f"Made by `taichi-mps study accuracy --out {out} --runs {runs_dir}`. Each configuration "
         f"ran in its own process on 1 thread ({workers} at a time in the last call; a run's time is that of the "
         "call that made it, so runs made beside other jobs read slower). The dam break is "
         "`cases/dam_break_2d.toml` with adaptive dt; the still tank is `cases/hydrostatic_2d.toml` run to "
         f"{HYDRO_END:g} s, its floor pressure averaged over the last {NOISE_WINDOW:g} s. f32 runs only with "
         f"CG tolerances >= {F32_MIN_TOL:g} (f32 cannot reach a smaller relative residual). Errors are relative; "
         "the front errors are the mean (and largest) over the Martin & Moyce times with 1.2 <= Z <= 3.5.", "",
         "![error against run time](accuracy.png)", "",
         "Run time is the time stepping alone; the first step (set-up, compile or cache load) is in its own column.",
         "",
         "| scene | l0 | precision | CG tol | particles | run time [s] | first step [s] | front vs MM mean / max | "
         "front vs MPS mean / max | height max | floor p error | p noise [Pa] | status |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    L += [_row_md(r) for r in rows]
    db = [r for r in rows if r["scene"] == "dam_break"]
    hy = [r for r in rows if r["scene"] == "hydrostatic"]
    rec_db, rec_hy = recommend(db, "front_mps_mean"), recommend(hy, "floor_p_err")
    L += ["", "## What a user gets in what time", "",
          "Per resolution, the fastest precision and tolerance whose error stays within 10 % (relative) or "
          "0.1 percentage point of the f64, tol 1e-8 run at the same l0:", ""]
    for l0 in sorted(set(rec_db) | set(rec_hy), reverse=True):
        parts = []
        if l0 in rec_db:
            r = rec_db[l0]
            parts.append(f"dam break front {100 * r['front_mm_mean']:.1f} % from Martin & Moyce, "
                         f"{100 * r['front_mps_mean']:.1f} % from the MPS curve in {r['loop_s']:.0f} s "
                         f"({r['precision']}, tol {r['tol']:g})")
        if l0 in rec_hy:
            r = rec_hy[l0]
            parts.append(f"still-tank floor pressure within {100 * r['floor_p_err']:.2f} % "
                         f"(noise {r['p_noise']:.1f} Pa) in {r['loop_s']:.0f} s for {HYDRO_END:g} s "
                         f"({r['precision']}, tol {r['tol']:g})")
        L.append(f"- **l0 = {l0:g}**: " + "; ".join(parts) + ".")
    atomic_write_text(out / "ACCURACY.md", "\n".join(L) + "\n")
    return rows


if __name__ == "__main__":        # one configuration: python -m taichi_mps.apps.study SPEC_JSON RESULT_PATH
    from taichi_mps.io.files import atomic_write_text
    res = run_config(json.loads(sys.argv[1]))
    atomic_write_text(Path(sys.argv[2]), json.dumps(res, indent=2))


# ---------------------------------------------------------------------------------- equivalence
EQUIV_END = 0.6          # [s] the gradual dam break (T = 0.2 s) past its first P1 impact
# (precision, CG tol, extra --set overrides, threads); the reference is f64 at tol 1e-10 on 1 thread
EQUIV_REFERENCE = ("f64", 1e-10, (), 1)
# the settings to compare: the defaults as the bench runs them (2 threads); f64 at 1e-8
# tolerance and two looser ones; one with the reference's settings whose rows are re-sorted every
# 11 steps instead of 10: only the round-off differs, so it shows how far round-off alone moves
# each measure of this flow; and one a hundred times tighter than the reference, which shows
# whether the reference itself has converged in the tolerance; and the reference's settings with the
# modified incomplete factorisation in place of SSOR: the same equation solved to the same residual
EQUIV_CANDIDATES = (("defaults", None, (), 2), ("f64", 1e-8, (), 1), ("f64", 1e-6, (), 1), ("f32", 1e-6, (), 1),
                    ("f64", 1e-10, ("solver.reorder_every=11",), 1), ("f64", 1e-12, (), 1),
                    ("f64", 1e-10, ("solver.preconditioner=dilu",), 1))


def _equiv_name(prec, tol, extra=(), threads=1):
    base = "defaults" if tol is None else f"{prec}_tol={tol:g}"
    return base + "".join(f",{e}" for e in extra) + (f",threads={threads}" if threads != 1 else "")


def _equiv_label(prec, tol, extra=(), threads=1):
    """(precision, CG tol) columns of the table; the defaults as the case file gives them."""
    if tol is None:
        d = Solver()
        prec, tol = f"{d.precision} (defaults)", d.cg_tol
    notes = list(extra) + ([f"{threads} threads"] if threads != 1 else [])
    return prec, tol, " ".join(notes)


def gradual_measures(run_dir):
    """P1 arrival, the filtered P1 impact peak (as the report takes it) and the surge front on
    the floor at every snapshot between the first floor contact and the arrival at P1."""
    from taichi_mps.analysis.measures import surge_front
    from taichi_mps.analysis.report import Run, run_measures
    run = Run(Path(run_dir))
    m = run_measures(run)
    l0 = run.case.domain.l0
    # a second arrival, of the bulk: the filtered P1 first at the head of two particle layers
    t, p = run.probe("P1")
    wet = np.nonzero(p >= run.case.fluid.rho * run.case.fluid.gravity * 2 * l0)[0]
    wetted = float(t[wet[0]]) if len(wet) else math.nan
    re_n = run.case.model.re_n * l0
    fronts = {}
    for f in sorted((Path(run_dir) / "snapshots").glob("*.npz")):
        z = np.load(f)
        t = float(z["t"])
        if t > m["arrival_P1_s"]:
            break
        x = surge_front(dict(x=z["x"], kind=z["kind"], active=z["active"]), l0, re_n)
        if math.isfinite(x) and x > run.case.dam_face_x:
            fronts[round(t, 6)] = x
    return dict(arrival=m["arrival_P1_s"], wetted=wetted, impact=m["impact_P1_Pa"], impact_time=m["impact_P1_time_s"],
                fronts=fronts)


def _until(t):
    """The table's "front within 1 % up to" cell: a time, or "–" where the first common sample already differs more."""
    return "–" if not math.isfinite(t) else f"{t:.3f}"


def run_equivalence(cases_dir, runs_dir, out_dir, workers=2, log=print):
    """The gradual dam break (T = 0.2 s, l0 = 0.002) to EQUIV_END with the reference settings
    (f64, CG tol 1e-10) and with each candidate; writes EQUIVALENCE.md and equivalence.csv."""
    from taichi_mps.apps.sweep import is_finished, run_one
    runs_dir, out_dir = Path(runs_dir), Path(out_dir)
    runs_dir.mkdir(parents=True, exist_ok=True)
    case = str((Path(cases_dir) / "gradual_dam_2d.toml").resolve())
    specs = []
    for prec, tol, extra, threads in (EQUIV_REFERENCE,) + EQUIV_CANDIDATES:
        name = _equiv_name(prec, tol, extra, threads)
        sets = [] if tol is None else [f"solver.precision={prec}", f"solver.cg_tol={tol:g}"]
        if not is_finished(runs_dir / name):
            specs.append(dict(name=name, values={}, dir=str(runs_dir / name), case=case, threads=threads, arch="cpu",
                              end_time=EQUIV_END, no_frames=True, sets=sets + list(extra)))
    log(f"equivalence: {len(specs)} runs to do")
    for _, r in each_completed(run_one, specs, workers=workers):
        log(f"  {r['name']}: {r['status']}" + (f" ({r.get('error')})" if r["status"] != "completed" else ""))
    ref = gradual_measures(runs_dir / _equiv_name(*EQUIV_REFERENCE))
    rows = []
    for cand in EQUIV_CANDIDATES:
        c = gradual_measures(runs_dir / _equiv_name(*cand))
        prec, tol, extra = _equiv_label(*cand)
        # snapshot times differ between runs (adaptive dt): the candidate's front, interpolated to
        # the reference's snapshot times inside the candidate's own span
        tc = np.array(sorted(c["fronts"]))
        xc = np.array([c["fronts"][t] for t in tc])
        common = [t for t in sorted(ref["fronts"]) if len(tc) > 1 and tc[0] <= t <= tc[-1]]
        diffs = [abs(np.interp(t, tc, xc) - ref["fronts"][t]) / ref["fronts"][t] for t in common]
        front = max(diffs) if diffs else math.nan
        until = math.nan           # the front stays within 1 % of the reference's up to this time
        for t, dfr in zip(common, diffs):
            if dfr > 0.01:
                break
            until = t
        rows.append(dict(precision=prec, tol=tol, extra=extra, front_max_rel=front, n_fronts=len(common),
                         front_1pct_until=until,
                         wetted=c["wetted"], wetted_rel=abs(c["wetted"] - ref["wetted"]) / ref["wetted"],
                         arrival=c["arrival"], arrival_rel=abs(c["arrival"] - ref["arrival"]) / ref["arrival"],
                         impact=c["impact"], impact_rel=abs(c["impact"] - ref["impact"]) / ref["impact"],
                         ok=bool(front <= 0.01 and abs(c["arrival"] - ref["arrival"]) <= 0.01 * ref["arrival"]
                                 and abs(c["impact"] - ref["impact"]) <= 0.05 * ref["impact"])))
    from taichi_mps.io.files import atomic_write_text
    out_dir.mkdir(parents=True, exist_ok=True)
    cols = ["precision", "tol", "extra", "front_max_rel", "n_fronts", "front_1pct_until", "arrival", "arrival_rel", "wetted", "wetted_rel", "impact",
            "impact_rel", "ok"]
    atomic_write_text(out_dir / "equivalence.csv",
                      "\n".join([",".join(cols)] + [",".join(_fmt(r[k]) for k in cols) for r in rows]) + "\n")
    L = ["# Settings against the f64, CG tol 1e-10 reference", "",
         f"Made by `taichi-mps study equivalence --out {out_dir}`: `cases/gradual_dam_2d.toml` (T = 0.2 s, "
         f"l0 = 0.002) to t = {EQUIV_END:g} s with each setting, on 1 thread unless the row says. Bars: surge front (largest relative "
         "difference over the snapshots between the first floor contact and the arrival at P1) and P1 arrival "
         "within 1 %, filtered P1 impact peak within 5 %.", "",
         "P1 arrival is the report's: the first fluid particle within 2 l0 of P1. P1 wetted is a second, bulk "
         "measure: the first time the filtered P1 reaches the head of two particle layers, rho g 2 l0 (39 Pa). "
         "Front within 1 % up to: the last snapshot before the front first differs by more than 1 %; – where the "
         "first common snapshot already does.", "",
         "The defaults are the reference's settings (f64, CG tol 1e-10, docs/studies.md: Accuracy and settings); their row is a run "
         "of the case file as it is, on 2 threads, as the bench times it.", "",
         f"Reference: P1 arrival {ref['arrival']:.4f} s, wetted {ref['wetted']:.4f} s, impact peak "
         f"{ref['impact']:.0f} Pa at {ref['impact_time']:.4f} s, {len(ref['fronts'])} front samples.", "",
         "| precision | CG tol | surge front, largest difference | front within 1 % up to [s] | P1 arrival [s] | "
         "difference | P1 wetted [s] | difference | P1 impact peak [Pa] | difference | within the bars |",
         "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        L.append(f"| {r['precision']} | {r['tol']:g}{' (' + r['extra'] + ')' if r['extra'] else ''} | "
                 f"{100 * r['front_max_rel']:.2f} % ({r['n_fronts']} times) | {_until(r['front_1pct_until'])} | "
                 f"{r['arrival']:.4f} | {100 * r['arrival_rel']:.2f} % | {r['wetted']:.4f} | "
                 f"{100 * r['wetted_rel']:.2f} % | {r['impact']:.0f} | "
                 f"{100 * r['impact_rel']:.1f} % | {'yes' if r['ok'] else 'no'} |")
    atomic_write_text(out_dir / "EQUIVALENCE.md", "\n".join(L) + "\n")
    return ref, rows


# ---------------------------------------------------------------------------------- stability
# (name, case file, overrides, what it probes); every run is `taichi-mps run --no-frames`
_G4 = ["domain.l0=0.004", "time.end_time=1.0"]
_G2 = ["domain.l0=0.002", "time.end_time=0.5"]
STABILITY_CASES = (
    [(f"courant_{c:g}", "gradual_dam_2d.toml", _G4 + [f"time.courant_target={c:g}", "time.dt=0.001"],
      f"adaptive dt at Courant {c:g} (dt capped at 1e-3 s, ten times the default)") for c in (0.05, 0.1, 0.2, 0.5, 1.0)]
    + [("dt_cap_2e-3", "gradual_dam_2d.toml", _G4 + ["time.dt=0.002"],
        "adaptive dt at Courant 0.1 with its cap at 2e-3 s: above the limit of the water at rest (docs/studies.md, stability)")]
    + [("fixed_dt_courant_limit", "gradual_dam_2d.toml", _G4 + ["time.adaptive=false", "time.dt=2e-4"],
        "fixed dt 2e-4 s, no adaptation: the Courant limit (0.2) must stop it")]
    + [(f"T_{T:g}", "gradual_dam_2d.toml", _G4 + [f"dam.T={T:g}"], f"dam withdrawn over T = {T:g} s")
       for T in (0.01, 5.0)]
    + [(f"gamma_{g:g}", "gradual_dam_2d.toml", _G4 + [f"model.gamma={g:g}"], f"mixed-source gamma = {g:g}")
       for g in (0.0, 0.01, 0.5, 1.0)]
    + [(f"nu_{nu:g}", "gradual_dam_2d.toml", _G2 + [f"fluid.nu={nu:g}"],
        f"viscosity {nu:g} m^2/s at l0 = 0.002 (adaptive dt keeps the viscous limit)") for nu in (0.0, 1e-6, 1e-3, 1e-2)]
    + [("nu_0.01_fixed_dt", "gradual_dam_2d.toml", _G2 + ["fluid.nu=0.01", "time.adaptive=false"],
        "viscosity 1e-2 m^2/s with a fixed dt of 1e-4 s above its limit: must stop before any work")]
    + [("column_0.38", "gradual_dam_2d.toml", _G4 + ["dam.height=0.38", "dam.T=0.2", "water.0.max=[0.1, 0.38]"],
        "a 0.38 m column in the 0.4 m tank")]
    + [("layer_3_particles", "hydrostatic_2d.toml", ["domain.l0=0.004", "water.0.max=[0.4, 0.012]"],
        "a layer three particles thick at rest")]
    + [("splash_out_of_the_top", "gradual_dam_2d.toml", _G4 + ["dam.height=0.38", "dam.T=0", "water.0.max=[0.1, 0.38]",
                                                            "domain.ceiling=1.0"],
        "instantaneous break of the 0.38 m column with the box closed at the wall top: run-up leaves")]
    + [("rest_10s", "hydrostatic_2d.toml", ["domain.l0=0.008", "time.end_time=10.0"],
        "10 s of hydrostatic rest: pressure drift and noise")]
    + [("rest_10s_l0.004", "hydrostatic_2d.toml", ["domain.l0=0.004", "time.end_time=10.0"],
        "10 s of hydrostatic rest at l0 = 0.004")]
    + [("precision_f32", "gradual_dam_2d.toml", _G4 + ["solver.precision=f32", "solver.cg_tol=1e-6"], "f32"),
       ("precision_f64", "gradual_dam_2d.toml", _G4 + ["solver.precision=f64"], "f64")]
)


# water at rest: stable means still at rest at the end; the rest_10s* rows also get drift and noise
REST_CASES = {c[0] for c in STABILITY_CASES if c[0].startswith("rest_10s")} | {"layer_3_particles"}
REST_SPEED = 0.05                                   # [m/s] the still-tank bar (docs/studies.md, stability)


def stability_row(run_dir, name, what, result):
    """One row of the stability table from a run directory and its run_one result."""
    import csv
    row = dict(case=name, what=what, outcome="", message="", courant_max=math.nan, p_abs_max=math.nan, u_end=math.nan,
               lost=math.nan, escaped=math.nan, volume_error=math.nan, wall_s=result.get("wall_time_s", math.nan),
               t_end=math.nan, steps=math.nan)
    summ = Path(run_dir) / "summary.json"
    if not summ.is_file():
        row["outcome"] = "stopped"
        row["message"] = (result.get("error") or "").replace("error: ", "")
        return row
    s = load_summary(summ)
    row.update(t_end=s["t_end"], steps=s["steps"], escaped=s["n_escaped"],
               lost=s["n_fluid"] - s["n_fluid_active_end"] - s["n_escaped"])
    l0 = _l0_of(run_dir)
    with open(Path(run_dir) / "stats.csv") as f:
        data = list(csv.DictReader(f))
    if data:
        row["u_end"] = float(data[-1]["courant"]) * l0 / float(data[-1]["dt"])
        row["courant_max"] = max(float(d["courant"]) for d in data)
        row["p_abs_max"] = max(float(d["p_abs_max"]) for d in data)
        nd0, nd1 = float(data[0]["nd_mean"]), float(data[-1]["nd_mean"])
        row["volume_error"] = nd0 / nd1 - 1.0 if nd1 > 0 else math.nan
    msg = s.get("message", "")
    if s["status"] == "completed" and name in REST_CASES and row.get("u_end", 0.0) > REST_SPEED:
        row["outcome"] = "unstable"
        msg = (f"ran to its end, but the water at rest moves at {row['u_end']:.3f} m/s at the end "
               f"(bar {REST_SPEED} m/s)")
    elif s["status"] == "completed":
        row["outcome"] = "stable"
    elif "NaN" in msg or "Inf" in msg:
        row["outcome"] = "diverged"
    else:
        row["outcome"] = "stopped"
    row["message"] = msg
    probes = Path(run_dir) / "probes.csv"
    if name.startswith("rest_10s") and probes.is_file():
        with open(probes) as f:
            pr = list(csv.DictReader(f))
        t = np.array([float(d["t"]) for d in pr])
        p = np.array([float(d["floor_centre_raw"]) for d in pr])
        first, last = (t > 0.5) & (t <= 1.5), t > t[-1] - 1.0
        row["drift_pa"] = float(p[last].mean() - p[first].mean())
        row["noise_pa"] = float(p[last].std())
        row["floor_p_err"] = float(abs(p[last].mean() - 1000 * 9.81 * 0.2) / (1000 * 9.81 * 0.2))
        row["series"] = (t[::50].tolist(), p[::50].tolist())
        row["l0"] = l0
    return row


def _l0_of(run_dir):
    from taichi_mps.case import load_case
    return load_case(Path(run_dir) / "case.toml").domain.l0


def run_stability(cases_dir, runs_dir, out_dir, workers=2, only=None, log=print):
    from taichi_mps.apps.sweep import run_one
    runs_dir, out_dir = Path(runs_dir), Path(out_dir)
    runs_dir.mkdir(parents=True, exist_ok=True)
    specs = []
    for name, fname, sets, what in STABILITY_CASES:
        if only and name not in only:
            continue
        specs.append(dict(name=name, values={}, dir=str(runs_dir / name), case=str((Path(cases_dir) / fname).resolve()),
                          threads=1, arch="cpu", no_frames=True, sets=sets, what=what))
    done = {}
    todo = []
    for sp in specs:
        res_file = runs_dir / f"{sp['name']}.result.json"
        if res_file.is_file():
            done[sp["name"]] = json.loads(res_file.read_text())
        else:
            todo.append(sp)
    log(f"stability study: {len(specs)} cases, {len(todo)} to run")
    from taichi_mps.io.files import atomic_write_text
    for _, r in each_completed(run_one, todo, workers=workers):
        atomic_write_text(runs_dir / f"{r['name']}.result.json", json.dumps(r, indent=2))
        done[r["name"]] = r
        log(f"  {r['name']}: {r['status']} in {r['wall_time_s']:.0f} s")
    rows = [stability_row(runs_dir / sp["name"], sp["name"], sp["what"], done[sp["name"]]) for sp in specs]
    write_stability(rows, out_dir, runs_dir)
    return rows


_STABILITY_LABELS = {"dt_cap_2e-3": "adaptive dt, cap 2e-3 s", "fixed_dt_courant_limit": "fixed dt 2e-4 s",
                     "nu_0.01_fixed_dt": "ν = 0.01 m²/s, fixed dt", "column_0.38": "0.38 m column",
                     "layer_3_particles": "layer 3 particles thick", "splash_out_of_the_top": "splash, closed top",
                     "rest_10s": "10 s at rest, l0 = 0.008", "rest_10s_l0.004": "10 s at rest, l0 = 0.004",
                     "precision_f32": "f32", "precision_f64": "f64"}


def stability_label(name):
    """A stability case's name in words, for the figure's rows."""
    if name in _STABILITY_LABELS:
        return _STABILITY_LABELS[name]
    key, _, value = name.partition("_")
    words = {"courant": "adaptive dt, Courant {}", "T": "dam withdrawn over {} s", "gamma": "γ = {}",
             "nu": "ν = {} m²/s"}
    return words[key].format(value) if key in words else name


def write_stability(rows, out, runs_dir="runs/stability"):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from taichi_mps.io.files import atomic_write_text
    out.mkdir(parents=True, exist_ok=True)
    cols = ["case", "outcome", "t_end", "steps", "courant_max", "u_end", "p_abs_max", "lost", "escaped", "volume_error",
            "wall_s", "message"]
    atomic_write_text(out / "stability.csv", "\n".join([",".join(cols)] + [
        ",".join(_fmt(r.get(k)).replace(",", ";") for k in cols) for r in rows]) + "\n")
    L = ["# Stability: stiff and extreme cases", "",
         f"Made by `taichi-mps study stability --out {out} --runs {runs_dir}`, each case a "
         "`taichi-mps run` on 1 thread. Outcome: *stable* (ran to its end), *stopped* (the run or the case check "
         "stopped it with the message shown), *diverged* (NaN or Inf, stopped and named), *unstable* (water at "
         f"rest that ran to its end moving faster than {REST_SPEED} m/s). Volume error: the "
         "relative change of the fluid volume estimated from the mean number density of the fluid, "
         "⟨n*⟩(first step) / ⟨n*⟩(last step) − 1. Lost: fluid particles gone without being counted as escaped.", "",
         "| case | what | outcome | reached [s] | largest Courant | speed at the end [m/s] | largest abs p [Pa] | "
         "lost | escaped | volume error | wall [s] | message |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        f = lambda v, spec: (format(v, spec) if isinstance(v, (int, float)) and math.isfinite(v) else "–")  # noqa
        L.append(f"| {r['case']} | {r['what']} | {r['outcome']} | {f(r['t_end'], '.3f')} | {f(r['courant_max'], '.3f')} | "
                 f"{f(r['u_end'], '.3f')} | "
                 f"{f(r['p_abs_max'], '.0f')} | {f(r['lost'], '.0f')} | {f(r['escaped'], '.0f')} | "
                 f"{f(100 * r['volume_error'] if isinstance(r['volume_error'], float) else r['volume_error'], '.1f')} % | "
                 f"{f(r['wall_s'], '.0f')} | {r['message'] or ''} |")
    rest = [r for r in rows if "series" in r]
    if rest:
        L += ["", "**10 s at rest**: floor pressure drift between t = 0.5–1.5 s and the last second, noise "
                  "(std, last second) and the mean's distance from ρgH (`rest_10s.png`):", ""]
        L += [f"- {r['case']} (l0 = {r['l0']:g}): drift {r['drift_pa']:+.2f} Pa, noise {r['noise_pa']:.2f} Pa, "
              f"mean {100 * r['floor_p_err']:.2f} % from ρgH, largest speed at the end {r['u_end']:.4f} m/s"
              for r in rest]
        fig, ax = plt.subplots(figsize=(7, 3))
        for r in rest:
            ax.plot(*r["series"], lw=0.8, label=stability_label(r["case"]))
        ax.axhline(1000 * 9.81 * 0.2, color="k", ls="--", lw=0.8, label="ρgH")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("floor pressure [Pa]")
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / "rest_10s.png", dpi=90)
        plt.close(fig)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    names = [stability_label(r["case"]) for r in rows]
    colours = ["tab:green" if r["outcome"] == "stable" else ("tab:orange" if r["outcome"] == "stopped" else "tab:red")
               for r in rows]
    axes[0].barh(names, [r["p_abs_max"] if math.isfinite(r["p_abs_max"]) else 0 for r in rows], color=colours)
    axes[0].set_xscale("log")
    axes[0].set_xlabel("largest |p| [Pa] (green stable, orange stopped, red diverged or unstable)")
    for k, r in enumerate(rows):
        if not (isinstance(r["steps"], (int, float)) and r["steps"] > 0):
            # refused before its first step: no bar, say so in the row
            for ax in axes:
                ax.text(0.02, k, "refused before any work (message in STABILITY.md)", transform=ax.get_yaxis_transform(),
                        va="center", fontsize=7, color="tab:orange")
    axes[1].barh(names, [abs(100 * r["volume_error"]) if math.isfinite(r["volume_error"]) else 0 for r in rows],
                 color=colours)
    axes[1].set_xlabel("|volume error| [%]")
    axes[1].set_yticklabels([])
    fig.tight_layout()
    fig.savefig(out / "stability.png", dpi=90)
    plt.close(fig)
    L += ["", "![largest pressure and volume error per case](stability.png)"]
    atomic_write_text(out / "STABILITY.md", "\n".join(L) + "\n")

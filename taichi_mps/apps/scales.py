"""The scale matrix: instantaneous dam breaks of many sizes and resolutions, each judged on the
boundedness and noise of its pressure (``taichi-mps study scales``).

A run is a column H high and L = (L/H) H long at the left end of a tank L + 3H long (walls 2H
high), released at t = 0 and run to t sqrt(g/H) = 8 with the case defaults (adaptive dt capped at
1e-4 s), one probe on the far wall at 0.1 H. Its measures, all in units of rho g H:

* ``p_min``, ``p_max``: the fluid's pressure range over every output before the front reaches the far
  wall: before the surge front (the rule of ``measures.surge_front``) comes within 2 l0 of it, or water (a
  particle with 3 fluid neighbours, ``measures.touches_wall``) does at any height; the bar is [-0.5, 1.5];
* ``probe_min``, ``probe_max``: the raw far-wall probe for t sqrt(g/H) >= 4; the bar is [-1, 4];
* ``probe_rms``: the rms of (raw - its 10 ms centred mean) over the same time; the bar is 0.2.
"""
import csv
import json
import math
from taichi_mps.apps.jobs import each_completed
from pathlib import Path

import numpy as np

from taichi_mps.case import CaseError, case_from_dict, case_to_toml, load_case, parse_overrides
from taichi_mps.core.kinds import FLUID
from taichi_mps.analysis.measures import surge_front, touches_wall
from taichi_mps.io.files import atomic_write_text, load_summary
from taichi_mps.analysis.signals import moving_average_t

HEIGHTS = (0.1, 0.3, 0.6)          # column height H [m]
ASPECTS = (0.5, 1.0, 2.0)          # L / H
RESOLUTIONS = (50, 100)            # H / l0
EXTRA = ((0.3, 1.0, 150), (0.1, 0.5, 200))
T_END = 8.0                        # t sqrt(g/H)
LATE = 4.0                         # the probe's measures from this t sqrt(g/H) on
OUTPUTS = 32                       # outputs over the run
NOISE_WINDOW = 0.010               # [s] the centred mean the probe's noise is taken about
BARS = dict(p_min=-0.5, p_max=1.5, probe_min=-1.0, probe_max=4.0, probe_rms=0.2)
G = 9.81


def configurations():
    """(H, L/H, H/l0) of every run: the 3 x 3 matrix at each resolution, then the finer extras."""
    rows = [(h, a, r) for r in RESOLUTIONS for h in HEIGHTS for a in ASPECTS]
    return rows + list(EXTRA)


def config_name(H, aspect, res):
    return f"H{H:g}_LH{aspect:g}_res{res:d}"


def case_text(H, aspect, res):
    """The TOML of one run: every derived length a whole number of l0."""
    l0 = H / res
    n_len = int(round(aspect * res)) + 3 * res           # tank length L + 3H in l0
    length = n_len * l0
    t_end = T_END / math.sqrt(G / H)
    return "\n".join([
        f'name = "{config_name(H, aspect, res)}"',
        f'description = "scale matrix: H = {H:g} m, L/H = {aspect:g}, H/l0 = {res}"',
        "", "[domain]", "dim = 2", f"l0 = {l0!r}", f"tank_length = {length!r}", f"tank_height = {2 * res * l0!r}",
        "", "[time]", "dt = 1e-4", "adaptive = true", f"end_time = {t_end!r}",
        "", "[output]", f"frames_every = {t_end / OUTPUTS!r}", f"pressure_max = {1000.0 * G * H!r}",
        "", "[[water]]", "min = [0.0, 0.0]", f"max = [{int(round(aspect * res)) * l0!r}, {H!r}]",
        "", "[[probes]]", 'name = "far"', f"position = [{length!r}, {0.1 * H!r}]", ""])


def measure(run_dir, H, aspect, res):
    """The scale measures of one finished (or stopped) run directory."""
    run_dir = Path(run_dir)
    l0 = H / res
    rgh = 1000.0 * G * H
    length = (int(round(aspect * res)) + 3 * res) * l0
    summ = load_summary(run_dir / "summary.json")
    row = dict(name=config_name(H, aspect, res), H=H, LH=aspect, H_l0=res, l0=l0,
               n_fluid=summ.get("n_fluid"), status=summ.get("status"), t_end=summ.get("t_end"),
               t_end_star=summ.get("t_end", 0.0) * math.sqrt(G / H), message=summ.get("message", ""),
               wall_s=summ.get("wall_time_s"))
    pmin, pmax, p999, t_reach = math.inf, -math.inf, -math.inf, math.nan
    for f in sorted((run_dir / "snapshots").glob("*.npz")):
        z = np.load(f)
        snap = dict(x=z["x"], kind=z["kind"], active=z["active"])
        fl = (z["kind"] == FLUID) & z["active"]
        front = surge_front(snap, l0, 2.1 * l0)
        if (np.isfinite(front) and front >= length - 2 * l0) or touches_wall(snap, l0, 2.1 * l0, length):
            t_reach = float(z["t"])
            break
        pmin = min(pmin, float(z["p"][fl].min()) / rgh)
        pmax = max(pmax, float(z["p"][fl].max()) / rgh)
        p999 = max(p999, float(np.percentile(z["p"][fl], 99.9)) / rgh)
    # p_999: the largest 99.9th percentile over the same outputs, what the bulk does (not a bar)
    row.update(p_min=pmin, p_max=pmax, p_999=p999, t_reach_star=t_reach * math.sqrt(G / H))
    with open(run_dir / "probes.csv") as fh:
        data = np.array([[float(v) for v in r[:2]] for r in list(csv.reader(fh))[1:]])
    t, raw = data[:, 0], data[:, 1] / rgh
    late = t * math.sqrt(G / H) >= LATE
    if late.any():
        mean = moving_average_t(t, raw, NOISE_WINDOW)[late]
        row.update(probe_min=float(raw[late].min()), probe_max=float(raw[late].max()),
                   probe_rms=float(np.sqrt(np.mean((raw[late] - mean) ** 2))))
    else:
        row.update(probe_min=math.nan, probe_max=math.nan, probe_rms=math.nan)
    row["passes"] = bool(row["status"] == "completed" and row["p_min"] >= BARS["p_min"]
                         and row["p_max"] <= BARS["p_max"] and row["probe_min"] >= BARS["probe_min"]
                         and row["probe_max"] <= BARS["probe_max"] and row["probe_rms"] <= BARS["probe_rms"])
    return row


def scale_case(H, aspect, res, overrides=None):
    """The Case of one run of the matrix (``case_text``), with ``overrides`` (dotted keys to values)."""
    import tomllib
    from taichi_mps.case import apply_override, case_from_dict
    data = tomllib.loads(case_text(H, aspect, res))
    for key, value in (overrides or {}).items():
        apply_override(data, key, value)
    return case_from_dict(data)


def run_scales(runs_dir, out_dir, workers=2, sets=(), only=None, checkpoint=True, log=print):
    """Run (or resume) every configuration (or those named in ``only``), then write scales.csv,
    SCALES.md and scales.png with every configuration measured at these settings so far: the ones
    run now, and those with a result in ``runs_dir`` or a row kept in ``out_dir``."""
    from taichi_mps.apps.sweep import case_difference, run_one
    runs_dir, out_dir = Path(runs_dir), Path(out_dir)
    (runs_dir / "cases").mkdir(parents=True, exist_ok=True)
    specs = []
    for H, a, r in configurations():
        name = config_name(H, a, r)
        cpath = runs_dir / "cases" / f"{name}.toml"
        text = case_text(H, a, r)
        if not cpath.is_file() or cpath.read_text() != text:
            atomic_write_text(cpath, text)
        t_end = T_END / math.sqrt(G / H)
        specs.append(dict(name=name, values=dict(H=H, LH=a, res=r), dir=str(runs_dir / name), case=str(cpath.resolve()),
                          threads=1, arch="cpu", no_frames=True, sets=list(sets),
                          checkpoint_every=(t_end / 8 if checkpoint else None), cfg=(H, a, r),
                          selected=not only or name in only))
    # every run's case as it resolves (each default written out), so that a row or a result of other
    # settings, or of other defaults, is never taken for this one
    for sp in specs:
        sp["resolved"] = case_to_toml(load_case(sp["case"], parse_overrides(sp["sets"])).resolved())
        if (runs_dir / f"{sp['name']}.result.json").is_file() and (Path(sp["dir"]) / "case.toml").is_file():
            diff = case_difference(sp["dir"], sp)
            if diff is not None:
                raise CaseError(f"{sp['dir']} holds a run of another case ({diff}); it is kept: move it (and "
                                f"{sp['name']}.result.json) away or choose another --runs")
    # done: a result in the runs directory, or a row kept in the output from the same resolved case
    # (its run directory may be gone; delete rows/NAME.json to run it again)
    done = {sp["name"]: sp for sp in specs if (runs_dir / f"{sp['name']}.result.json").is_file()
            or load_row(out_dir, sp["name"], sp["resolved"]) is not None}
    todo = [sp for sp in specs if sp["selected"] and sp["name"] not in done]
    log(f"scale matrix: {sum(sp['selected'] for sp in specs)} runs, {len(todo)} to run")
    for sp, res in each_completed(run_one, todo, workers=workers):
        # a run that ended (to its end, or stopped by a guard) is a result; one that was killed from
        # outside left a 'running' summary and its checkpoint, and resumes next time
        summ = Path(sp["dir"]) / "summary.json"
        if summ.is_file() and json.loads(summ.read_text()).get("status") in ("completed", "failed"):
            atomic_write_text(runs_dir / f"{sp['name']}.result.json", json.dumps(res, indent=2))
        log(f"  {sp['name']}: {res['status']} in {res['wall_time_s']:.0f} s")
    rows, missing = [], []
    for sp in specs:
        if (runs_dir / f"{sp['name']}.result.json").is_file():
            row = measure(sp["dir"], *sp["cfg"])
            save_row(out_dir, row, sp["resolved"], sets)
            rows.append(row)
        else:
            kept = load_row(out_dir, sp["name"], sp["resolved"])
            if kept is not None:
                log(f"  {sp['name']}: its run directory is gone; the row measured from it is kept")
                rows.append(kept)
            else:
                missing.append(sp["name"])
    write_scales(rows, out_dir, sets, missing)
    return rows


def _row_path(out_dir, name):
    return Path(out_dir) / "rows" / f"{name}.json"


def save_row(out_dir, row, resolved, sets):
    """Keep one run's measured row in the study's output (rows/NAME.json), with the case it ran as
    resolved (every default written out) and the overrides given, so the table can be remade after
    the (large) run directory is gone."""
    path = _row_path(out_dir, row["name"])
    path.parent.mkdir(parents=True, exist_ok=True)
    clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()}
    atomic_write_text(path, json.dumps(dict(row=clean, resolved=resolved, sets=list(sets)), indent=1))


def load_row(out_dir, name, resolved):
    """The kept row of a configuration, or None unless it was measured from this very resolved case
    (a row of other settings or of other defaults never enters the table). The two are compared as
    loaded cases, as the sweep compares a run's case.toml: a row kept before a setting existed matches
    when that setting is at its default (a new option's default is the model as it was), and a derived
    value spelled out matches the 0 that stands for it (Case.resolved)."""
    import tomllib
    path = _row_path(out_dir, name)
    if not path.is_file():
        return None
    rec = json.loads(path.read_text())
    try:
        kept = case_to_toml(case_from_dict(tomllib.loads(rec.get("resolved") or "")).resolved())
    except (CaseError, tomllib.TOMLDecodeError):
        return None
    if kept != case_to_toml(case_from_dict(tomllib.loads(resolved)).resolved()):
        return None
    return {k: (math.nan if v is None else v) for k, v in rec["row"].items()}


def _f(v, nd=2):
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{nd}f}"


def write_scales(rows, out, sets=(), missing=()):
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cols = ["name", "H", "LH", "H_l0", "l0", "n_fluid", "status", "t_end_star", "t_reach_star", "p_min", "p_max",
            "p_999", "probe_min", "probe_max", "probe_rms", "passes", "wall_s", "message"]
    body = [[r.get(c) for c in cols] for r in rows]
    import io
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(cols)
    w.writerows(body)
    atomic_write_text(out / "scales.csv", buf.getvalue())
    L = ["# The scale matrix", "",
         "Instantaneous dam breaks in a tank L + 3H long, to t√(g/H) = 8 (`taichi-mps study scales`"
         + (" with " + " ".join(f"`--set {s}`" for s in sets) if sets else ", the defaults") + ").",
         "Pressures in ρgH. Fluid range: every output before the front reaches the far wall (bar −0.5 … 1.5).",
         "Far-wall probe at 0.1 H, raw, for t√(g/H) ≥ 4: range (bar −1 … 4) and rms about its 10 ms centred "
         "mean (bar 0.2). The fluid's 99.9th percentile (the largest over the same outputs) shows whether a "
         "fluid maximum is the bulk or a few particles; it is not a bar.", "",
         "| H [m] | L/H | H/l0 | fluid particles | status | reached t√(g/H) | fluid p | 99.9 % | probe | probe rms "
         "| passes |",
         "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        st = r["status"] if r["status"] == "completed" else f"{r['status']}: {r['message'][:90]}"
        L.append(f"| {r['H']:g} | {r['LH']:g} | {r['H_l0']} | {r['n_fluid']} | {st} | {_f(r['t_end_star'])} | "
                 f"{_f(r['p_min'])} … {_f(r['p_max'])} | {_f(r.get('p_999'))} | "
                 f"{_f(r['probe_min'])} … {_f(r['probe_max'])} | "
                 f"{_f(r['probe_rms'], 3)} | {'yes' if r['passes'] else 'no'} |")
    n_ok = sum(r["passes"] for r in rows)
    L += ["", f"{n_ok} of {len(rows)} runs pass every bar."]
    if missing:
        L += ["", "Not yet run at these settings: " + ", ".join(missing) + "."]
    L.append("")
    atomic_write_text(out / "SCALES.md", "\n".join(L))
    if rows:
        _plot(rows, out / "scales.png")


def _plot(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 1.6 + 0.3 * len(rows)))
    labels = [f"H={r['H']:g}, L/H={r['LH']:g}, H/l0={r['H_l0']}" for r in rows]
    y = np.arange(len(rows))
    ax = axes[0]
    for k, r in enumerate(rows):
        c = "tab:green" if r["passes"] else "tab:red"
        ax.plot([r["p_min"], r["p_max"]], [k, k], "-", color=c, lw=3)
        ax.plot([r["probe_min"], r["probe_max"]], [k + 0.25, k + 0.25], ":", color=c, lw=2)
    ax.axvspan(BARS["p_min"], BARS["p_max"], color="0.9", zorder=0, label="fluid bar")
    ax.axvline(BARS["probe_min"], color="0.5", ls=":", lw=1)
    ax.axvline(BARS["probe_max"], color="0.5", ls=":", lw=1, label="probe bar")
    ax.set_yticks(y)
    ax.set_yticklabels(labels, fontsize=7)
    ax.set_xlabel("pressure / ρgH")
    ax.set_title("solid: fluid, before the front reaches the far wall\ndotted: far-wall probe, t√(g/H) ≥ 4", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    ax = axes[1]
    ax.barh(y, [r["probe_rms"] if math.isfinite(r["probe_rms"]) else 0.0 for r in rows],
            color=["tab:green" if r["passes"] else "tab:red" for r in rows])
    ax.axvline(BARS["probe_rms"], color="k", ls="--", lw=1, label="bar 0.2")
    ax.set_yticks(y)
    ax.set_yticklabels([])
    ax.set_xlabel("rms of (raw − 10 ms centred mean) / ρgH")
    ax.set_title("far-wall probe noise, t√(g/H) ≥ 4", fontsize=9)
    ax.legend(fontsize=7)
    fig.suptitle("Scale matrix: green passes every bar, red does not")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)

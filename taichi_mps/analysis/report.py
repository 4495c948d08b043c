"""``taichi-mps report``: the figures, tables and REPORT.md of a 2D gradual dam-break sweep.

Input: a sweep directory whose runs differ in ``dam.T`` (``taichi-mps sweep CASE --param
dam.T=...``). Everything written is a function of the run outputs only, so the same sweep
always gives the same files. The claims of the paper are checked from data; nothing
is adjusted to match.
"""
import csv
import math
from pathlib import Path

import numpy as np

from taichi_mps.case import load_case
from taichi_mps.core.kinds import FLUID
from taichi_mps.render.frames import PRESSURE_COLORMAP
from taichi_mps.analysis.measures import IMPACT_WINDOW, first_impact, surge_front
from taichi_mps.io.files import load_summary
from taichi_mps.analysis.signals import moving_average_t
from taichi_mps.analysis.stats import dash_format, sample_stats

FIG3_TIMES = (0.075, 0.14, 0.25)
FIG5_TIMES = (0.1, 0.2, 0.3, 0.4)
FIG7_TIMES = (0.15, 0.3, 0.45, 0.6)
SLAP_SPLIT = 0.45
# (file, T, moments, columns, panel label, title) of the single-run particle figures
SNAPSHOT_FIGURES = (
    ("fig3_T0.2.png", 0.2, FIG3_TIMES, 3, "T = 0.2 s", "Fig. 3 analogue: gradual break, T = 0.2 s"),
    ("fig5_instantaneous.png", 0.0, FIG5_TIMES, 2, "instantaneous", "Fig. 5 analogue: instantaneous break"),
    ("fig7_T0.6.png", 0.6, FIG7_TIMES, 2, "T = 0.6 s", "Fig. 7 analogue: T = 0.6 s"),
)          # the paper: slap for T <= 0.4 s, smooth nappe for T >= 0.5 s
DPI = 100


# ---------------------------------------------------------------- reading runs
class Run:
    """The outputs of one run directory."""

    def __init__(self, d: Path):
        self.dir = Path(d)
        self.summary = load_summary(self.dir / "summary.json")
        self.case = load_case(self.dir / "case.toml")
        self.T = self.case.dam.T if self.case.dam is not None else float("nan")
        self.l0 = self.case.domain.l0
        self.probes = _read_csv(self.dir / "probes.csv")
        self.discharge = _read_csv(self.dir / "discharge.csv") if (self.dir / "discharge.csv").exists() else None
        self.snaps = sorted((self.dir / "snapshots").glob("*.npz"))
        self._snap_t = None

    @property
    def completed(self):
        return self.summary.get("status") == "completed"

    def snapshot_at(self, t):
        if self._snap_t is None:
            self._snap_t = np.array([float(np.load(p)["t"]) for p in self.snaps])
        k = int(np.argmin(np.abs(self._snap_t - t)))
        z = np.load(self.snaps[k])
        return {key: z[key] for key in z.files}

    def probe(self, name, filtered=True):
        return self.probes["t"], self.probes[f"{name}_{'filtered' if filtered else 'raw'}"]

    def floor_probes(self):
        return [p.name for p in self.case.probes if abs(p.position[1]) < 1e-12]


def _read_csv(path):
    with open(path) as f:
        rows = list(csv.reader(f))
    head, data = rows[0], np.array(rows[1:], dtype=float)
    return {h: data[:, k] for k, h in enumerate(head)}


def load_sweep(sweep_dir: Path):
    if not Path(sweep_dir).is_dir():
        raise FileNotFoundError(f"{sweep_dir}: no such directory (expected a sweep directory, one run per T)")
    runs = []
    for d in sorted(Path(sweep_dir).iterdir()):
        if d.is_dir() and (d / "summary.json").is_file():
            runs.append(Run(d))
    if not runs:
        raise FileNotFoundError(f"{sweep_dir}: no run directories with summary.json")
    runs.sort(key=lambda r: r.T)
    return runs


# ---------------------------------------------------------------- measures
def run_measures(run: Run):
    """One summary.csv row."""
    s = run.summary
    m = dict(T=run.T, status=s["status"], t_end=s["t_end"])
    p1 = s["probes"].get("P1", {})
    m["arrival_P1_s"] = p1.get("arrival_time", float("nan"))
    m["peak_P1_Pa"] = p1.get("peak_filtered", float("nan"))
    m["peak_P1_time_s"] = p1.get("peak_time", float("nan"))
    m["impact_P1_Pa"], m["impact_P1_time_s"] = float("nan"), float("nan")
    if math.isfinite(m["arrival_P1_s"]) and "P1_filtered" in run.probes:
        m["impact_P1_Pa"], m["impact_P1_time_s"] = first_impact(*run.probe("P1"), m["arrival_P1_s"])
    best = (-math.inf, "", float("nan"))
    # the falling block hits the floor before the front reaches the right wall: look for the slap
    # between t = 0 and the arrival at P1 (later floor loads are run-up and reflected waves)
    t_slap = m["arrival_P1_s"] if math.isfinite(m["arrival_P1_s"]) else math.inf
    for name in run.floor_probes():
        t, p = run.probe(name)
        p = np.where(t <= t_slap, p, -np.inf)
        k = int(np.argmax(p))
        if p[k] > best[0]:
            best = (float(p[k]), name, float(t[k]))
    m["peak_floor_Pa"], m["peak_floor_probe"], m["peak_floor_time_s"] = best
    n_fluid = s["n_fluid"]
    m["fluid_lost"] = n_fluid - s["n_fluid_active_end"] - s["n_escaped"]
    m["escaped"] = s["n_escaped"]
    d = run.discharge
    if d is not None:
        vtot = s["discharge"]["volume_total"]
        dv = d["V_down"][-1] - d["V_down"][0]
        m["volume_down_change"] = float(dv)
        m["volume_flux_integral"] = float(s["discharge"]["volume_flux_integral"])
        m["volume_mismatch_pct"] = 100.0 * abs(m["volume_flux_integral"] - dv) / vtot
    m["wall_time_s"] = s["wall_time_s"]
    m["steps"] = s["steps"]
    m["steps_per_s"] = s["steps_per_s"]
    return m


def slap_stage_times(run: Run, m):
    """Data-picked moments of Fig. 6: overflow at T/2, slap at the floor peak, run-up at the
    P1 peak, steady flow half-way between slap and P1 arrival."""
    over = 0.5 * run.T
    slap = m["peak_floor_time_s"]
    arr = m["arrival_P1_s"]
    run_up = m["impact_P1_time_s"] if math.isfinite(m["impact_P1_time_s"]) else m["peak_P1_time_s"]
    steady = 0.5 * (slap + arr) if math.isfinite(arr) else slap + 0.1
    return [("overflow", over), ("slap", slap), ("steady flow", steady), ("run-up", run_up)]


def linear_fit(x, y):
    x, y = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if len(x) < 2:
        return float("nan"), float("nan"), float("nan")
    a, b = np.polyfit(x, y, 1)
    ss_res = float(np.sum((y - (a * x + b)) ** 2))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan")
    return float(a), float(b), r2


# ---------------------------------------------------------------- drawing
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def draw_particles(ax, snap, run: Run, title):
    x, kind, act, p = snap["x"], snap["kind"], snap["active"], snap["p"]
    dam = snap["is_dam"] & act
    wall = (kind != FLUID) & act & ~dam
    fl = (kind == FLUID) & act
    ms = max(0.3, 0.8 * (0.002 / run.l0) ** -1)
    ax.scatter(x[wall, 0], x[wall, 1], s=ms, c="0.6", marker="s", linewidths=0, rasterized=True)
    ax.scatter(x[dam, 0], x[dam, 1], s=ms, c="#8c564b", marker="s", linewidths=0, rasterized=True)
    sc = ax.scatter(x[fl, 0], x[fl, 1], s=ms, c=p[fl], cmap=PRESSURE_COLORMAP, vmin=run.case.output.pressure_min,
                    vmax=run.case.output.pressure_max, linewidths=0, rasterized=True)
    ax.set_xlim(-0.01, 0.41)
    ax.set_ylim(-0.01, 0.26)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x [m]", fontsize=8)
    ax.set_ylabel("y [m]", fontsize=8)
    ax.tick_params(labelsize=7)
    return sc


def particle_panels(path, panels, ncols, suptitle):
    """panels: list of (run, t, title)."""
    plt = _plt()
    n = len(panels)
    nrows = int(math.ceil(n / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.2 * ncols + 0.8, 2.2 * nrows + 0.5), squeeze=False,
                             layout="constrained")
    sc = None
    for k, (run, t, title) in enumerate(panels):
        ax = axes[k // ncols][k % ncols]
        snap = run.snapshot_at(t)
        sc = draw_particles(ax, snap, run, f"{title} (t = {float(snap['t']):.3f} s)")
    for k in range(n, nrows * ncols):
        axes[k // ncols][k % ncols].axis("off")
    fig.suptitle(suptitle, fontsize=10)
    if sc is not None:
        cb = fig.colorbar(sc, ax=axes, shrink=0.8, pad=0.02)
        cb.set_label("pressure [Pa]", fontsize=8)
        cb.ax.tick_params(labelsize=7)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    _plt().close(fig)


# ---------------------------------------------------------------- the report
def load_ensemble(ens_dir: Path):
    """Per T (float): the completed members' arrays of arrival [s] and first peak [Pa], from ensemble.csv
    (``taichi-mps ensemble``)."""
    path = Path(ens_dir) / "ensemble.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{ens_dir}: no ensemble.csv (made by 'taichi-mps ensemble')")
    by_T = {}
    with open(path) as fh:
        members = list(csv.DictReader(fh))
    for r in members:
        if r["status"] != "completed" or r["T"] == "":
            continue
        a, p = float(r["arrival_s"]), float(r["first_peak_Pa"])
        if math.isfinite(a) and math.isfinite(p):
            e = by_T.setdefault(round(float(r["T"]), 6), ([], []))
            e[0].append(a)
            e[1].append(p)
    if not by_T:
        raise FileNotFoundError(f"{path}: no completed member with an arrival and a first peak")
    return {T: (np.array(a), np.array(p)) for T, (a, p) in sorted(by_T.items())}


def ensemble_means(ens):
    """Per T: (members, arrival mean, sd, first peak mean, sd) of load_ensemble's arrays; an sd is NaN
    for a lone member."""
    return {T: (len(a), *sample_stats(a)[:2], *sample_stats(p)[:2]) for T, (a, p) in ens.items()}


def make_report(sweep_dir: Path, out: Path, ensemble: Path | None = None):
    """The report of a sweep; with ``ensemble`` (a ``taichi-mps ensemble`` directory) Fig. 8a/8b and their
    claims come from the ensemble means, with the members and their standard deviation shown."""
    plt = _plt()
    out = Path(out)
    ens = load_ensemble(ensemble) if ensemble is not None else None
    runs = load_sweep(sweep_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = [run_measures(r) for r in runs]
    by_T = {round(r.T, 6): (r, m) for r, m in zip(runs, rows) if r.completed}
    files = []

    # summary.csv
    cols = ["T", "status", "t_end", "arrival_P1_s", "impact_P1_Pa", "impact_P1_time_s", "peak_P1_Pa",
            "peak_P1_time_s", "peak_floor_Pa",
            "peak_floor_probe", "peak_floor_time_s", "fluid_lost", "escaped", "volume_down_change",
            "volume_flux_integral", "volume_mismatch_pct", "wall_time_s", "steps", "steps_per_s"]
    with open(out / "summary.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for m in rows:
            w.writerow([_fmt(m.get(c, "")) for c in cols])
    files.append("summary.csv")

    # Figs. 3, 5, 7: one run at fixed moments
    for name, T, times, ncols, label, title in SNAPSHOT_FIGURES:
        if T in by_T:
            particle_panels(out / name, [(by_T[T][0], t, label) for t in times], ncols, title)
            files.append(name)
    if 0.2 in by_T:
        r = by_T[0.2][0]
        # Fig. 4
        d = r.discharge
        t = d["t"]
        qflux_s = moving_average_t(t, d["Q_flux"], r.case.output.discharge_window)
        fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True)
        a1.plot(t, d["Q"], label="dV_down/dt (5 ms differences)", lw=1)
        a1.plot(t, qflux_s, label="flux across the section (5 ms mean)", lw=1)
        a1.set_ylabel("Q [m²/s]")
        a1.legend(fontsize=8)
        a1.set_title("Fig. 4 analogue: discharge at the dam site, T = 0.2 s", fontsize=10)
        dtv = np.diff(np.concatenate([[0.0], t]))
        a2.plot(t, d["V_down"] - d["V_down"][0], label="V_down(t) − V_down(0)", lw=1)
        a2.plot(t, np.cumsum(d["Q_flux"] * dtv), label="∫ Q_flux dt", lw=1)
        vtot = r.summary["discharge"]["volume_total"]
        a2.axhline(vtot, color="0.5", ls=":", lw=1, label="total water volume")
        a2.set_xlabel("t [s]")
        a2.set_ylabel("volume [m²]")
        a2.legend(fontsize=8)
        a2.set_title(f"cumulative check: end mismatch {by_T[0.2][1]['volume_mismatch_pct']:.2f} % of the water volume",
                     fontsize=9)
        _save(fig, out / "fig4_discharge_T0.2.png")
        files.append("fig4_discharge_T0.2.png")
    # Fig. 6
    panels = []
    for T in (0.2, 0.3, 0.4):
        if T in by_T:
            r, m = by_T[T]
            for stage, t in slap_stage_times(r, m):
                panels.append((r, t, f"T = {T:g} s, {stage}"))
    if panels:
        particle_panels(out / "fig6_stages.png", panels, 4, "Fig. 6 analogue: overflow, slap, steady flow, run-up")
        files.append("fig6_stages.png")

    done = [m for m in rows if m["status"] == "completed"]
    Ts = np.array([m["T"] for m in done])
    arr = np.array([m["arrival_P1_s"] for m in done])
    peak = np.array([m["impact_P1_Pa"] for m in done])
    peak_all = np.array([m["peak_P1_Pa"] for m in done])
    floor = np.array([m["peak_floor_Pa"] for m in done])
    Ts_runs = Ts.copy()              # the sweep's own T (the floor-probe figure); the ensemble's may differ
    if ens is not None:
        means = ensemble_means(ens)
        Ts = np.array(sorted(ens))
        _, arr, arr_sd, peak, peak_sd = (np.array(c) for c in zip(*(means[T] for T in Ts)))
    a, b, r2 = linear_fit(Ts, arr)
    grad = Ts > 0
    ag, bg, r2g = linear_fit(Ts[grad], arr[grad])
    # Fig. 8a
    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    if ens is not None:
        for T in Ts:
            ax.plot(np.full(len(ens[T][0]), T), ens[T][0], ".", color="0.6", ms=4)
        ax.errorbar(Ts, arr, yerr=arr_sd, fmt="o", capsize=3,
                    label="arrival at P1: ensemble mean ± sd (grey: members)")
    else:
        ax.plot(Ts, arr, "o", label="arrival at P1")
    xx = np.linspace(0, max(Ts.max(), 0.1), 50)
    if math.isfinite(a):
        ax.plot(xx, a * xx + b, "-", lw=1, label=f"fit, all runs: {a:.3f} T + {b:.3f}, R² = {r2:.3f}")
    if math.isfinite(ag):
        ax.plot(xx, ag * xx + bg, "--", lw=1, label=f"fit, T ≥ 0.2: {ag:.3f} T + {bg:.3f}, R² = {r2g:.3f}")
    ax.set_xlabel("T [s]")
    ax.set_ylabel("arrival time at P1 [s]")
    ax.legend(fontsize=7)
    ax.set_title("Fig. 8a analogue", fontsize=10)
    _save(fig, out / "fig8a_arrival.png")
    files.append("fig8a_arrival.png")
    # Fig. 8b
    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    if ens is not None:
        for T in Ts:
            ax.plot(np.full(len(ens[T][1]), T), ens[T][1], ".", color="0.6", ms=4)
        ax.errorbar(Ts[grad], peak[grad], yerr=peak_sd[grad], fmt="o-", capsize=3,
                    label=f"gradual: first impact peak, ensemble mean ± sd")
        if (~grad).any():
            ax.errorbar(Ts[~grad], peak[~grad], yerr=peak_sd[~grad], fmt="r*", ms=12, capsize=3,
                        label="instantaneous (T = 0), ensemble mean ± sd")
        ax.plot([], [], ".", color="0.6", label="members")
    else:
        ax.plot(Ts[grad], peak[grad], "o-", label=f"gradual: first impact peak (≤ {IMPACT_WINDOW:g} s after arrival)")
        ax.plot(Ts[grad], peak_all[grad], "s--", mfc="none", lw=0.8, label="gradual: largest over the run")
    if (~grad).any() and ens is None:
        ax.plot(Ts[~grad], peak[~grad], "r*", ms=12, label="instantaneous (T = 0), first impact peak")
        ax.plot(Ts[~grad], peak_all[~grad], "r^", mfc="none", ms=8, label="instantaneous, largest over the run")
    ax.set_xlabel("T [s]")
    ax.set_ylabel("filtered P1 pressure [Pa]")
    ax.legend(fontsize=8)
    ax.set_title("Fig. 8b analogue", fontsize=10)
    _save(fig, out / "fig8b_peak_p1.png")
    files.append("fig8b_peak_p1.png")
    # P1 histories
    fig, ax = plt.subplots(figsize=(7.0, 4.0))
    for r in runs:
        if not r.completed:
            continue
        t, p = r.probe("P1")
        ax.plot(t, p, lw=0.8, label=f"T = {r.T:g} s")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("filtered P1 pressure [Pa]")
    ax.legend(fontsize=7, ncol=3)
    ax.set_title("P1 (right wall, y = 0.05 m): all runs", fontsize=10)
    _save(fig, out / "p1_histories.png")
    files.append("p1_histories.png")
    # slap detection
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9.5, 3.8))
    a1.plot(Ts_runs, floor, "o-")
    a1.axvline(SLAP_SPLIT, color="0.5", ls=":", lw=1)
    a1.set_xlabel("T [s]")
    a1.set_ylabel("peak filtered floor pressure [Pa]")
    a1.set_title("largest floor-probe peak downstream of the dam", fontsize=9)
    for T in (0.2, 0.4, 0.6, 0.9):
        if T in by_T:
            r, m = by_T[T]
            t, p = r.probe(m["peak_floor_probe"]) if m["peak_floor_probe"] else (None, None)
            if t is not None:
                a2.plot(t, p, lw=0.8, label=f"T = {T:g} s ({m['peak_floor_probe']})")
    a2.set_xlim(0, 1.0)
    a2.set_xlabel("t [s]")
    a2.set_ylabel("filtered pressure [Pa]")
    a2.legend(fontsize=7)
    a2.set_title("the floor probe with the largest peak", fontsize=9)
    _save(fig, out / "slap_floor_probes.png")
    files.append("slap_floor_probes.png")

    made = dict(sweep=str(sweep_dir), out=str(out), ensemble=None if ensemble is None else str(ensemble),
                T=",".join(f"{r.T:g}" for r in runs))
    (out / "REPORT.md").write_text(_report_md(runs, rows, done, by_T, (a, b, r2), (ag, bg, r2g), files, ens, made))
    files.append("REPORT.md")
    return files


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.6g}"
    return v


def _verdict(ok, pending):
    if pending:
        return "pending: the sweep is not finished"
    return "reproduced" if ok else "not reproduced"


def _report_md(runs, rows, done_rows, by_T, fit_all, fit_grad, files, ens, made):
    a, b, r2 = fit_all
    ag, bg, r2g = fit_grad
    Ts = [m["T"] for m in done_rows]
    arr = [m["arrival_P1_s"] for m in done_rows]
    peak = {round(m["T"], 6): m["impact_P1_Pa"] for m in done_rows}
    means = ensemble_means(ens) if ens is not None else None
    if means is not None:          # Fig. 8a/8b's claims on the ensemble means
        Ts = list(means)
        arr = [means[T][1] for T in Ts]
        peak = {T: means[T][3] for T in Ts}
    floor = {round(m["T"], 6): m["peak_floor_Pa"] for m in done_rows}
    case = runs[0].case
    L = []
    L.append("# Gradual dam-break in 2D: the paper's §2.1–2.3 against taichi-mps\n")
    L.append(f"Made by `taichi-mps report` from a sweep of {len(runs)} runs of `cases/{case.name}.toml` "
             f"(l0 = {case.domain.l0:g} m, Δt = {case.time.dt:g} s, adaptive = {str(case.time.adaptive).lower()}, "
             f"end time {case.time.end_time:g} s). Figures and `summary.csv` are in this folder.\n")
    done = sum(m["status"] == "completed" for m in rows)
    L.append(f"Runs completed: {done} of {len(rows)}. Total wall time of the runs: "
             f"{sum(m['wall_time_s'] for m in rows) / 60:.1f} min (each run on one core).\n")
    L.append("## Per run\n")
    L.append("| T [s] | status | P1 arrival [s] | P1 impact peak [Pa] | at [s] | P1 largest [Pa] | at [s] "
             "| floor peak [Pa] | probe | at [s] "
             "| fluid lost | escaped | discharge mismatch [% of volume] | wall [s] | steps/s |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for m in rows:
        L.append(f"| {m['T']:g} | {m['status']} | {m['arrival_P1_s']:.4f} | {m['impact_P1_Pa']:.0f} | "
                 f"{m['impact_P1_time_s']:.4f} | {m['peak_P1_Pa']:.0f} | "
                 f"{m['peak_P1_time_s']:.4f} | {m['peak_floor_Pa']:.0f} | {m['peak_floor_probe']} | "
                 f"{m['peak_floor_time_s']:.4f} | {m['fluid_lost']} | {m['escaped']} | "
                 f"{m.get('volume_mismatch_pct', float('nan')):.2f} | {m['wall_time_s']:.0f} | {m['steps_per_s']:.1f} |")
    L.append("")
    L.append("Discharge is measured two independent ways: the rate of change of the fluid volume "
             "downstream of the dam's downstream face (N_down l0², differenced over 5 ms), and the flux "
             "Σ u_x l0² over a band of 2 l0 at that face divided by the band's width. The mismatch column is "
             "|∫Q_flux dt − ΔV_down| at the end, in % of the water volume (bar: 3 %).\n")

    if ens is not None:
        L.append("## Ensemble\n")
        L.append("Fig. 8a/8b and their claims use the means of an ensemble (`taichi-mps ensemble`): members differ "
                 "only in their initial positions, by round-off-sized offsets (`water.jitter`), so the spread is "
                 "what round-off alone does to these measures. The other figures are single realisations.\n")
        L.append("| T [s] | members | arrival mean [s] | sd [s] | cv | first peak mean [Pa] | sd [Pa] | cv | "
                 "standard error of the mean [Pa] |")
        L.append("|---|---|---|---|---|---|---|---|---|")
        cell = dash_format
        for T, (n, am, asd, pm, psd) in means.items():
            L.append(f"| {T:g} | {n} | {am:.4f} | {cell(asd, '.4f')} | {cell(100 * asd / am, '.2f', ' %')} | "
                     f"{pm:.0f} | {cell(psd, '.0f')} | {cell(100 * psd / pm, '.1f', ' %')} | "
                     f"{cell(psd / math.sqrt(n), '.0f')} |")
        L.append("")
    L.append("## The paper's claims\n")
    pending = len(done_rows) < len(rows)

    def _yes(ok):
        return _verdict(ok, pending)

    if len(done_rows) < len(rows):
        L.append(f"Only the {len(done_rows)} completed runs (T = "
                 + ", ".join(f"{m['T']:g}" for m in done_rows)
                 + " s) enter the claims below; the sweep is not finished.\n")
    L.append("| claim | our result | verdict |")
    L.append("|---|---|---|")
    # Fig 3
    if 0.2 in by_T:
        r = by_T[0.2][0]
        desc = []
        for t in FIG3_TIMES:
            s = r.snapshot_at(t)
            crest = _dam_crest(s)
            nd = _n_down(s, r)
            fr = _downstream_front(s, r)
            fr_txt = f"front on the floor at x = {fr:.3f} m" if math.isfinite(fr) else "no water on the floor yet"
            desc.append(f"t = {float(s['t']):.3f} s: dam crest at y = {crest:.3f} m, {nd} fluid particles "
                        f"downstream, {fr_txt}")
        L.append(f"| Fig. 3 (T = 0.2 s): first overflow at 0.075 s, arched surface with the dam near the floor "
                 f"at 0.14 s, collapsed column and thin front with splash at 0.25 s | {'; '.join(desc)} "
                 f"(`fig3_T0.2.png`) | compare the pictures |")
        m = by_T[0.2][1]
        d = r.discharge
        k = int(np.argmax(d["Q"]))
        L.append(f"| Fig. 4: discharge at the dam site, T = 0.2 s | peak Q = {d['Q'][k]:.4f} m²/s at t = "
                 f"{d['t'][k]:.3f} s; the two measures' integrals differ by {m['volume_mismatch_pct']:.2f} % of "
                 f"the volume (`fig4_discharge_T0.2.png`) | {'measured two ways, agree' if m['volume_mismatch_pct'] <= 3 else 'two measures disagree'} |")
    # slap
    slap = [floor[T] for T in floor if 0 < T <= 0.4 + 1e-9]
    smooth = [floor[T] for T in floor if T >= 0.5 - 1e-9]
    if slap and smooth:
        sep = min(slap) > max(smooth)
        L.append(f"| Fig. 6–7: the water block slaps the floor for T ≤ 0.4 s, a smooth nappe for T ≥ 0.5 s "
                 f"| largest floor-probe peak: T ≤ 0.4 s {min(slap):.0f}–{max(slap):.0f} Pa, T ≥ 0.5 s "
                 f"{min(smooth):.0f}–{max(smooth):.0f} Pa (`slap_floor_probes.png`, `fig6_stages.png`, "
                 f"`fig7_T0.6.png`) | {_yes(sep)}: the floor peaks {'separate' if sep else 'do not separate'} the two groups |")
    # Fig 8a
    inc = all(arr[k + 1] > arr[k] for k in range(len(arr) - 1) if math.isfinite(arr[k]) and math.isfinite(arr[k + 1]))
    L.append(f"| Fig. 8a: arrival time at P1 grows roughly linearly with T | arrival {arr[0]:.3f} s at T = {Ts[0]:g} "
             f"to {arr[-1]:.3f} s at T = {Ts[-1]:g}; {'rises at every step of T' if inc else 'does not rise at every step of T'}; "
             f"least squares over all runs {a:.3f} T + {b:.3f} s, R² = {r2:.3f}; over T ≥ 0.2 s R² = {r2g:.3f} "
             f"(`fig8a_arrival.png`) | {_yes(inc and r2 > 0.9)} |")
    # Fig 8b
    if 0.0 in peak:
        grad = {T: v for T, v in peak.items() if T > 0}
        top = max(peak, key=lambda T: peak[T])
        gtop = max(grad, key=lambda T: grad[T]) if grad else float("nan")
        glow = min(grad, key=lambda T: grad[T]) if grad else float("nan")
        after = sorted(T for T in grad if T >= gtop)
        falls = all(grad[after[k + 1]] < grad[after[k]] for k in range(len(after) - 1))
        L.append(f"| Fig. 8b: peak P1 pressure largest for the instantaneous break | largest at T = {top:g} s "
                 f"({peak[top]:.0f} Pa; instantaneous {peak[0.0]:.0f} Pa) (`fig8b_peak_p1.png`) | {_yes(top == 0.0)} |")
        lead, verdict = "", _yes(abs(gtop - 0.3) < 1e-9)
        second = sorted(grad, key=lambda T: grad[T])[-2] if len(grad) > 1 else None
        if means is not None and second is not None:
            # how far the leader's mean stands above the runner-up's, in standard errors of the difference
            (n1, _, _, _, s1), (n2, _, _, _, s2) = means[gtop], means[second]
            se = math.sqrt(s1 * s1 / n1 + s2 * s2 / n2)
            z = (grad[gtop] - grad[second]) / se if se > 0 else math.inf
            lead = f"; {grad[gtop] - grad[second]:.0f} Pa above T = {second:g} s ({grad[second]:.0f} Pa), "
            lead += (f"{z:.1f} standard errors of the difference" if math.isfinite(se)
                     else "the spread unknown (a lone member)")
            if not math.isfinite(se) and not pending:
                verdict += " by the means, but not resolved (no spread to judge it by)"
            elif z < 2.0 and not pending:
                verdict += " by the means, but not resolved (under 2 standard errors)"
        L.append(f"| Fig. 8b: among gradual breaks the peak is at T = 0.3 s | at T = {gtop:g} s ({grad[gtop]:.0f} Pa)"
                 f"{lead} | {verdict} |")
        L.append(f"| Fig. 8b: beyond that the peak falls with T, smallest at T = 0.9 s | "
                 f"{'falls at every step' if falls else 'does not fall at every step'} after T = {gtop:g} s; "
                 f"smallest at T = {glow:g} s ({grad[glow]:.0f} Pa) | {_yes(falls and abs(glow - 0.9) < 1e-9)} |")
    L.append("")
    L.append("## Discussion\n")
    L.append(_discussion(rows, by_T, peak, floor))
    L.append("\n## How this was made\n")
    L.append(f"```\ntaichi-mps sweep cases/gradual_dam_2d.toml --param dam.T={made['T']} "
             f"--out {made['sweep']} --workers 2\ntaichi-mps report {made['sweep']} --out {made['out']} --force"
             + (f" --ensemble {made['ensemble']}" if made["ensemble"] is not None else "") + "\n```\n")
    if ens is not None:
        L.append("The ensemble directory is made by `taichi-mps ensemble` (the commands are in docs/pressure.md, "
                 "Ensembles at l0 = 0.002).\n")
    L.append("Stage moments of Fig. 6 are picked from the data, not by eye: overflow at t = T/2 (the dam half "
             "down), slap at the time of the largest floor-probe peak, steady flow half-way between the slap and "
             "the arrival at P1, run-up at the P1 impact peak. The P1 impact peak is the largest filtered P1 pressure "
             f"within {IMPACT_WINDOW:g} s of the arrival at P1 (Fig. 8b uses it); the largest over the whole run, "
             "often from later sloshing, is listed beside it. Floor probes F1–F7 lie on the floor at x = 0.12 … 0.30 m. "
             "Probe pressure is the kernel-weighted mean of fluid and wall pressures within re_n, filtered by a "
             "centred 2 ms moving average.\n")
    return "\n".join(L) + "\n"


def _dam_crest(s):
    d = s["is_dam"] & s["active"]
    return float(s["x"][d, 1].max()) if d.any() else float("nan")


def _downstream_front(s, run):
    """Surge front (docs/studies.md) among the fluid particles downstream of the dam's face."""
    x_face = run.case.dam_face_x
    sub = dict(s)
    sub["active"] = s["active"] & (s["x"][:, 0] > x_face)
    fr = surge_front(sub, run.l0, run.case.model.re_n * run.l0)
    return fr if math.isfinite(fr) and fr > x_face else float("nan")


def _n_down(s, run):
    f = (s["kind"] == FLUID) & s["active"]
    x_face = run.case.dam_face_x
    return int((s["x"][f, 0] > x_face).sum())


def _discussion(rows, by_T, peak, floor):
    out = []
    worst = max((m.get("volume_mismatch_pct", 0.0) for m in rows), default=0.0)
    lost = sum(m["fluid_lost"] for m in rows)
    esc = sum(m["escaped"] for m in rows)
    out.append(f"- **Conservation.** Fluid particles lost without being counted: {lost} over all runs; "
               f"{esc} left the domain and were counted as escaped. The two discharge measures agree to "
               f"{worst:.2f} % of the water volume at worst.")
    failed = [m for m in rows if m["status"] != "completed"]
    if failed:
        out.append("- **Runs not finished:** " + "; ".join(
            f"T = {m['T']:g} s ({m['status']} at t = {m['t_end']:.3f} s)" for m in failed)
            + ". They are left out of the figures and claims.")
    if 0.0 in peak:
        grad = {T: v for T, v in peak.items() if T > 0}
        out.append(f"- **Peak P1 pressure.** The first impact peaks range {min(peak.values()):.0f}–"
                   f"{max(peak.values()):.0f} Pa; the gradual ones span "
                   f"{max(grad.values()) - min(grad.values()):.0f} Pa across T. At rest the probes are exact "
                   f"to 0.1 % (the still tank, docs/model.md), but in the violent phases a probe averages a few "
                   f"particles whose pressures spike when they collide, so the largest value over a run "
                   f"can come from such a spike rather than from the flow; both are listed.")
    slap = {T: v for T, v in floor.items() if 0 < T <= 0.4 + 1e-9}
    smooth = {T: v for T, v in floor.items() if T >= 0.5 - 1e-9}
    if slap and smooth:
        out.append(f"- **Slap.** The paper separates the slap (T ≤ 0.4 s) from the smooth nappe (T ≥ 0.5 s) by "
                   f"looking at the flow. Here the floor probes measure it: mean largest floor peak "
                   f"{np.mean(list(slap.values())):.0f} Pa for T ≤ 0.4 s against {np.mean(list(smooth.values())):.0f} Pa "
                   f"for T ≥ 0.5 s. Floor probes on a particle floor see the hydrostatic load of the water "
                   f"that has arrived as well as the impact, so a slap shows as a short peak above that "
                   f"level (right panel of `slap_floor_probes.png`).")
    out.append("- **Nothing here is tuned**: every run uses the committed case file with only `dam.T` changed; "
               "the model options are the defaults (docs/cases.md).")
    return "\n".join(out)

"""``taichi-mps report`` for a 3D gradual dam-break sweep (paper §2.4, Figs. 10-11).

Input: a sweep directory of 3D runs that differ in ``dam.T``. Output:

- ``summary.csv``: per run, arrival at P1, the first impact peak (largest filtered P1 within
  ``IMPACT_WINDOW`` after arrival), the peaks of the filtered P1 series before the reflected
  wave, particles lost, discharge check, wall time;
- ``fig10_T{T}.png``: the flow at fixed moments, perspective view coloured by pressure
  (:class:`taichi_mps.render.frames3d.Renderer3D`, z-buffered shaded spheres), one row per T in
  ``fig10_flow.png``, and ``fig10_side.png``: the orthographic side view coloured by speed;
- ``fig11_p1.png``: P1 pressure against time for every T;
- ``probes_T{T}.csv``: each run's probe table (t, raw and filtered P1), copied;
- ``comparison_2d_3d.csv``: arrival and first impact against a 2D sweep's ``summary.csv``;
- ``REPORT.md``: the tables, with the paper's statements beside what the runs give.

Everything written is a function of the run outputs (and the 2D table), so the same inputs
always give the same files. Taichi must be initialised before :func:`make_report_3d` (the
renderer's kernels).
"""
import csv
import math
from pathlib import Path

import numpy as np

from taichi_mps.analysis.measures import IMPACT_WINDOW
from taichi_mps.analysis.report import DPI, _fmt, _plt, _save, load_sweep, run_measures
from taichi_mps.render.frames import PRESSURE_COLORMAP

FIG10_TIMES = (0.15, 0.3, 0.45, 0.6)
PANEL_PX = 320                 # width of one rendered panel
PEAK_SPAN = 0.3                # [s] after arrival: the window of the peaks before the reflected wave
PEAK_MIN_FRACTION = 0.5        # a peak counts if it reaches this fraction of the window's largest value
PEAK_SEPARATION = 0.05         # [s] between counted peaks


def p1_peaks(t, p, arrival):
    """Local maxima of the filtered P1 series within PEAK_SPAN after arrival that reach
    PEAK_MIN_FRACTION of the window's largest value, at least PEAK_SEPARATION apart (the larger
    kept): [(time, Pa)], in time order."""
    if not math.isfinite(arrival):
        return []
    w = (t >= arrival) & (t <= arrival + PEAK_SPAN)
    idx = np.flatnonzero(w)
    if len(idx) < 3:
        return []
    tp, pp = t[idx], p[idx]
    top = pp.max()
    if not top > 0:
        return []
    cand = [k for k in range(1, len(pp) - 1) if pp[k] >= pp[k - 1] and pp[k] > pp[k + 1]
            and pp[k] >= PEAK_MIN_FRACTION * top]
    kept = []
    for k in sorted(cand, key=lambda k: -pp[k]):
        if all(abs(tp[k] - tp[j]) >= PEAK_SEPARATION for j in kept):
            kept.append(k)
    return [(float(tp[k]), float(pp[k])) for k in sorted(kept)]


def read_2d_summary(path):
    """{T: row} of a 2D report's summary.csv (None when the file is absent)."""
    path = Path(path) if path else None
    if path is None or not path.is_file():
        return None
    with open(path) as f:
        return {round(float(r["T"]), 6): r for r in csv.DictReader(f)}


def _panel_figure(path, renderer, runs, times, value, colour_label, axes_in_metres):
    """One row per run, one column per moment: each panel the renderer's picture (its own colour
    band cut off), titled with T and t, under one colour bar. Side views get x and y axes in
    metres (orthographic: the picture's pixels are a length scale); perspective views have none.
    Returns the panels' (x limits, y limits) in metres, row by row."""
    import matplotlib as mpl
    plt = _plt()
    ph, w = renderer.plot_height, renderer.width
    extent = renderer.extent
    nr, nc = len(runs), len(times)
    pw = 2.6
    fig, axes = plt.subplots(nr, nc, figsize=(pw * nc + 1.0, pw * ph / w * nr + 0.9), squeeze=False,
                             layout="constrained")
    for i, r in enumerate(runs):
        for j, t in enumerate(times):
            s = r.snapshot_at(t)
            img = renderer.render(s["x"], s["kind"], value(s), s["active"], float(s["t"]),
                                  is_dam=s["is_dam"])[:ph]
            ax = axes[i][j]
            ax.imshow(img, extent=extent, interpolation="nearest")
            ax.set_title(f"T = {r.T:g} s, t = {float(s['t']):.3f} s", fontsize=8)
            if axes_in_metres:
                ax.set_xlabel("x [m]", fontsize=7)
                ax.set_ylabel("y [m]", fontsize=7)
                ax.tick_params(labelsize=6)
            else:
                ax.set_axis_off()
    sm = mpl.cm.ScalarMappable(norm=mpl.colors.Normalize(renderer.vmin, renderer.vmax),
                               cmap=PRESSURE_COLORMAP)
    cb = fig.colorbar(sm, ax=axes, shrink=0.8, pad=0.01)
    cb.set_label(colour_label, fontsize=8)
    cb.ax.tick_params(labelsize=7)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return [[(ax.get_xlim(), ax.get_ylim()) for ax in row] for row in axes]


def make_report_3d(sweep_dir: Path, out: Path, compare_2d=None):
    from taichi_mps.render.frames3d import tank_renderer
    plt = _plt()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs = load_sweep(sweep_dir)
    if any(r.case.domain.dim != 3 for r in runs):
        raise ValueError(f"{sweep_dir}: not a 3D sweep")
    rows = []
    for r in runs:
        m = run_measures(r)
        if "P1_filtered" in r.probes:
            t, p = r.probe("P1")
            m["peaks"] = p1_peaks(t, p, m["arrival_P1_s"])
        else:
            m["peaks"] = []
        rows.append(m)
    done = [(r, m) for r, m in zip(runs, rows) if r.completed]
    files = []

    cols = ["T", "status", "t_end", "arrival_P1_s", "impact_P1_Pa", "impact_P1_time_s", "peak_P1_Pa",
            "peak_P1_time_s", "n_peaks", "peak1_time_s", "peak1_Pa", "peak2_time_s", "peak2_Pa", "fluid_lost",
            "escaped", "volume_mismatch_pct", "wall_time_s", "steps", "steps_per_s"]
    with open(out / "summary.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for m in rows:
            pk = m["peaks"] + [(float("nan"), float("nan"))] * 2
            m.update(n_peaks=len(m["peaks"]), peak1_time_s=pk[0][0], peak1_Pa=pk[0][1], peak2_time_s=pk[1][0],
                     peak2_Pa=pk[1][1])
            w.writerow([_fmt(m.get(c, "")) for c in cols])
    files.append("summary.csv")

    # the probe tables of the runs, as the runs wrote them
    for r, _ in done:
        name = f"probes_T{r.T:g}.csv"
        (out / name).write_bytes((r.dir / "probes.csv").read_bytes())
        files.append(name)

    # Fig. 10 analogues: perspective by pressure, side view by speed
    if done:
        c0 = done[0][0].case
        n = max(len(np.load(r.snaps[0])["kind"]) for r, _ in done)
        persp = tank_renderer(c0, n, view="perspective", width_px=PANEL_PX)
        side = tank_renderer(c0, n, view="side", vmin=0.0, vmax=2.0, label="m/s", width_px=PANEL_PX)
        rs = [r for r, _ in done]
        _panel_figure(out / "fig10_flow.png", persp, rs, FIG10_TIMES, lambda s: s["p"],
                      "pressure [Pa] (perspective view, walls on the camera's side left out)", False)
        _panel_figure(out / "fig10_side.png", side, rs, FIG10_TIMES, lambda s: np.linalg.norm(s["v"], axis=1),
                      "speed [m/s] (side view, orthographic)", True)
        files += ["fig10_flow.png", "fig10_side.png"]

    # Fig. 11 analogue
    fig, ax = plt.subplots(figsize=(7.0, 4.0))
    for r, m in done:
        t, p = r.probe("P1")
        line, = ax.plot(t, p, lw=0.9, label=f"T = {r.T:g} s")
        for tk, pk in m["peaks"]:
            ax.plot(tk, pk, "o", ms=4, color=line.get_color())
    ax.set_xlabel("t [s]")
    ax.set_ylabel("filtered P1 pressure [Pa]")
    ax.set_title("Fig. 11 analogue: P1 (right wall, y = 0.05 m, mid-width), 3D; dots: counted peaks", fontsize=9)
    ax.legend(fontsize=8)
    _save(fig, out / "fig11_p1.png")
    files.append("fig11_p1.png")

    # 2D-3D comparison
    two = read_2d_summary(compare_2d)
    comp = []
    if two is not None:
        for r, m in done:
            d2 = two.get(round(r.T, 6))
            if d2 is None:
                continue
            a2, i2 = float(d2["arrival_P1_s"]), float(d2["impact_P1_Pa"])
            comp.append(dict(T=r.T, arrival_2d_s=a2, arrival_3d_s=m["arrival_P1_s"],
                             arrival_diff_pct=100 * (m["arrival_P1_s"] / a2 - 1),
                             impact_2d_Pa=i2, impact_3d_Pa=m["impact_P1_Pa"],
                             impact_diff_pct=100 * (m["impact_P1_Pa"] / i2 - 1),
                             impact_time_2d_s=float(d2["impact_P1_time_s"]), impact_time_3d_s=m["impact_P1_time_s"]))
        ccols = ["T", "arrival_2d_s", "arrival_3d_s", "arrival_diff_pct", "impact_2d_Pa", "impact_3d_Pa",
                 "impact_diff_pct", "impact_time_2d_s", "impact_time_3d_s"]
        with open(out / "comparison_2d_3d.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(ccols)
            for c in comp:
                w.writerow([_fmt(c[k]) for k in ccols])
        files.append("comparison_2d_3d.csv")

    (out / "REPORT.md").write_text(_report_md(runs, rows, comp, files))
    files.append("REPORT.md")
    return files


def _report_md(runs, rows, comp, files):
    L = ["# 3D gradual dam break: report", "",
         "Made by `taichi-mps report` from the run directories alone (docs/studies.md, 3D). Paper §2.4: the 2D scene "
         f"{runs[0].case.domain.tank_width:g} m wide, l0 = {runs[0].l0:g} m, P1 on the right wall at y = 0.05 m, "
         "mid-width.", "",
         "| T [s] | status | end [s] | particles | arrival at P1 [s] | first impact [Pa] at [s] | peaks before the "
         "reflected wave [s: Pa] | escaped | lost | steps | wall time |",
         "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r, m in zip(runs, rows):
        pk = ", ".join(f"{t:.3f}: {p:.0f}" for t, p in m["peaks"]) or "—"
        L.append(f"| {r.T:g} | {m['status']} | {m['t_end']:.3f} | {r.summary['n_total']} | "
                 f"{m['arrival_P1_s']:.3f} | {m['impact_P1_Pa']:.0f} at {m['impact_P1_time_s']:.3f} | {pk} | "
                 f"{m['escaped']} ({100 * m['escaped'] / r.summary['n_fluid']:.2f} %) | {m['fluid_lost']} | {m['steps']} | "
                 f"{m['wall_time_s'] / 60:.1f} min |")
    L += ["", f"Peaks: local maxima of the filtered P1 series within {PEAK_SPAN:g} s after arrival that reach "
          f"{PEAK_MIN_FRACTION:g} of that window's largest value, at least {1000 * PEAK_SEPARATION:g} ms apart. "
          f"First impact: the largest filtered P1 within {IMPACT_WINDOW:g} s after arrival (as in 2D). "
          "Escaped: fluid particles that left the domain, deactivated and counted (of the fluid); lost: those "
          "neither active nor counted.", ""]
    if comp:
        L += ["## 2D against 3D", "",
              "| T [s] | arrival 2D [s] | arrival 3D [s] | difference | first impact 2D [Pa] | 3D [Pa] | difference |",
              "|---|---|---|---|---|---|---|"]
        for c in comp:
            L.append(f"| {c['T']:g} | {c['arrival_2d_s']:.3f} | {c['arrival_3d_s']:.3f} | "
                     f"{c['arrival_diff_pct']:+.1f} % | {c['impact_2d_Pa']:.0f} | {c['impact_3d_Pa']:.0f} | "
                     f"{c['impact_diff_pct']:+.1f} % |")
        L.append("")
    L += ["## The paper's statements (Figs. 10-11) and what the runs give", ""]
    two = [m for r, m in zip(runs, rows) if r.completed and len(m["peaks"]) >= 2]
    done = [m for r, m in zip(runs, rows) if r.completed]
    L.append(f"- *Two peaks before the reflected wave (run-up impact, then fall-back):* {len(two)} of {len(done)} "
             "runs show at least two counted peaks (table above).")
    if comp:
        worst_a = max(abs(c["arrival_diff_pct"]) for c in comp)
        worst_i = max(abs(c["impact_diff_pct"]) for c in comp)
        L.append(f"- *The first peak and the arrival times agree with 2D:* arrival within {worst_a:.1f} %, "
                 f"first impact within {worst_i:.0f} % (largest differences over the runs).")
    L += ["- *More splashing than 2D:* see `fig10_flow.png` (perspective, pressure) and `fig10_side.png` "
          "(side view, speed) beside the 2D figures in `renders/gradual_dam_2d/`.", "",
          "Files: " + ", ".join(f"`{f}`" for f in files), ""]
    return "\n".join(L)

"""Ensembles: the same case run from initial positions jittered by round-off-sized offsets
(``water.jitter``, one ``water.seed`` per member), through the sweep machinery (local workers or
a Dask scheduler), so that chaotic measures such as impact peaks come with their spread.

``ensemble.csv`` has one row per member: ``T`` (the dam's withdrawal time [s], blank for a case
without a dam), ``member``, ``status``, ``arrival_s`` and ``first_peak_Pa`` of the probe (the
largest filtered pressure within 0.25 s after arrival, ``measures.first_impact``);
``ENSEMBLE.md`` gives per T the members, the means with their standard errors, the standard
deviations, and the coefficients of variation with their 90 % intervals (``analysis.stats``).
"""
import csv
import io
import math
from pathlib import Path

from taichi_mps.analysis.stats import cv_interval, dash_format, sample_stats
from taichi_mps.case import CaseError
from taichi_mps.io.files import atomic_write_text, load_summary
from taichi_mps.apps.sweep import sweep

COLUMNS = ["T", "member", "status", "arrival_s", "first_peak_Pa"]


def _probe_name(case_path, probe, fixed):
    """The probe to tabulate: ``probe`` checked against the case's, or the case's first."""
    from taichi_mps.case import load_case
    from taichi_mps.case import parse_overrides
    names = [p.name for p in load_case(case_path, parse_overrides(list(fixed))).probes]
    if not names:
        raise CaseError(f"{case_path}: the case has no probe, so an ensemble has no arrival or peak to tabulate")
    if probe is not None and probe not in names:
        raise CaseError(f"--probe {probe}: the case has no probe of that name (it has {', '.join(names)})")
    return probe or names[0]


def tabulate_ensemble(case_path, out, *, probe=None, fixed=()):
    """ensemble.csv and ENSEMBLE.md from the member runs already in ``out``, running nothing (an
    ensemble still under way, or one to be finished later); returns the rows."""
    probe = _probe_name(case_path, probe, fixed)
    out = Path(out)
    if not out.is_dir():
        raise CaseError(f"--out {out}: no such ensemble directory to tabulate")
    rows = member_rows(out, probe)
    if not rows:
        raise CaseError(f"--out {out}: holds no member runs (directories named like 'dam.T=0.2,water.seed=3' "
                        "with a summary.json)")
    write_ensemble(rows, out)
    return rows


def run_ensemble(case_path, members, out, *, T_values=(), jitter=1e-6, probe=None, fixed=(), workers=1,
                 scheduler=None, threads=1, arch="cpu", checkpoint_every=None, log=print):
    """Run ``members`` jittered copies of the case for each withdrawal time in ``T_values`` (or once
    per member without); returns the rows of ensemble.csv."""
    if members < 1:
        raise CaseError(f"--members {members}: expected at least 1")
    probe = _probe_name(case_path, probe, fixed)
    params = [("water.seed", [str(m) for m in range(members)])]
    if T_values:
        params = [("dam.T", list(T_values))] + params
    fixed = [f"water.jitter={jitter!r}"] + list(fixed)
    res = sweep(case_path, params, Path(out), workers=workers, scheduler=scheduler, threads=threads, arch=arch,
                no_frames=True, fixed=fixed, checkpoint_every=checkpoint_every, log=log)
    done = {(r["values"].get("dam.T", ""), int(r["values"]["water.seed"])): (r["status"], Path(r["dir"])) for r in res}
    table = member_rows(Path(out), probe, done)
    write_ensemble(table, Path(out))
    return table


def member_rows(out, probe, done=None):
    """The ensemble.csv rows of every member run in ``out``: this call's (``done``: (T, member) -> the
    sweep's (status, run directory); its status covers runs that ended before writing a summary) and
    those of earlier calls into the same directory (other withdrawal times, or more members), sorted
    by T and member."""
    rows = {k: _member_row(k[0], k[1], st, d, probe) for k, (st, d) in (done or {}).items()}
    for d in sorted(out.iterdir()):
        key = _member_key(d.name)
        if key is not None and key not in rows and (d / "summary.json").is_file():
            rows[key] = _member_row(key[0], key[1], load_summary(d / "summary.json").get("status", ""), d, probe)
    return [rows[k] for k in sorted(rows, key=lambda k: (float(k[0]) if k[0] != "" else -1.0, k[1]))]


def _member_key(name):
    """(T, member) of a member run directory named by the sweep ('dam.T=0.2,water.seed=3' or 'water.seed=3'),
    or None."""
    vals = dict(part.split("=", 1) for part in name.split(",") if "=" in part)
    if "water.seed" not in vals or set(vals) - {"dam.T", "water.seed"}:
        return None
    try:
        return vals.get("dam.T", ""), int(vals["water.seed"])
    except ValueError:
        return None


def _member_row(T, member, status, run_dir, probe):
    row = dict(T=T, member=member, status=status, arrival_s=math.nan, first_peak_Pa=math.nan)
    sfile = run_dir / "summary.json"
    if sfile.is_file():
        pr = load_summary(sfile).get("probes", {}).get(probe)
        if pr is not None:
            row["arrival_s"] = pr["arrival_time"]
            row["first_peak_Pa"] = pr["first_peak_filtered"]
    return row


CV_LEVEL = 0.9      # the level of the coefficients of variation's intervals in ENSEMBLE.md


def summarise(rows):
    """Per T: the completed members, and for the arrival and the first peak the number of members
    with a value (``arrival_n``, ``peak_n``), the mean, its standard error, the sd, the cv and the
    cv's CV_LEVEL interval (``arrival_cv_lo``, ``arrival_cv_hi``, ...)."""
    out = []
    for T in sorted({r["T"] for r in rows}, key=lambda t: float(t) if t != "" else -1.0):
        sel = [r for r in rows if r["T"] == T and r["status"] == "completed"]
        row = dict(T=T, members=len(sel))
        for name, col in (("arrival", "arrival_s"), ("peak", "first_peak_Pa")):
            m, sd, cv, n = sample_stats([r[col] for r in sel])
            lo, hi = cv_interval(sd, m, n, CV_LEVEL)
            row.update({f"{name}_n": n, f"{name}_mean": m, f"{name}_se": sd / math.sqrt(n) if n else math.nan,
                        f"{name}_sd": sd, f"{name}_cv": cv, f"{name}_cv_lo": lo, f"{name}_cv_hi": hi})
        out.append(row)
    return out


def write_ensemble(rows, out):
    out.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(COLUMNS)
    for r in rows:
        w.writerow([r["T"], r["member"], r["status"], f"{r['arrival_s']:.6g}", f"{r['first_peak_Pa']:.6g}"])
    atomic_write_text(out / "ensemble.csv", buf.getvalue())
    L = ["# Ensemble", "", "Members differ only in their initial fluid positions (`water.jitter`, one `water.seed` "
         "each). First peak: the largest filtered probe pressure within 0.25 s after arrival. The statistics "
         "are over the completed members with a value (a completed member the water never reached has "
         "none). Each mean is given with its standard error (sd / sqrt(n)); each coefficient of variation "
         f"with its {100 * CV_LEVEL:.0f} % interval for normally distributed members (chi-square on n - 1); "
         "a few outlying members make that interval too narrow.", "",
         "| T [s] | members | arrival mean ± se [s] | sd [s] | cv | cv interval | "
         "first peak mean ± se [Pa] | sd [Pa] | cv | cv interval |",
         "|---|---|---|---|---|---|---|---|---|---|"]

    num = dash_format

    def pct(v, d):
        return dash_format(100 * v, f".{d}f", " %")

    def interval(lo, hi, d):
        return f"{100 * lo:.{d}f} … {100 * hi:.{d}f} %" if math.isfinite(lo) and math.isfinite(hi) else "–"
    for s in summarise(rows):
        L.append(f"| {s['T']} | {s['members']} | {num(s['arrival_mean'], '.4f')} ± {num(s['arrival_se'], '.4f')} | "
                 f"{num(s['arrival_sd'], '.4f')} | {pct(s['arrival_cv'], 2)} | "
                 f"{interval(s['arrival_cv_lo'], s['arrival_cv_hi'], 2)} | "
                 f"{num(s['peak_mean'], '.0f')} ± {num(s['peak_se'], '.0f')} | {num(s['peak_sd'], '.0f')} | "
                 f"{pct(s['peak_cv'], 1)} | {interval(s['peak_cv_lo'], s['peak_cv_hi'], 1)} |")
    atomic_write_text(out / "ENSEMBLE.md", "\n".join(L) + "\n")

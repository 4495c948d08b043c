"""Measures of a snapshot against the validation data."""
from pathlib import Path

import numpy as np

from taichi_mps.core.kinds import FLUID

DATA = Path(__file__).resolve().parents[1] / "data"     # the validation tables, each with its source in its header


IMPACT_WINDOW = 0.25       # [s] the first impact peak: the largest filtered probe pressure within this after arrival


def first_impact(t, filtered, arrival, window=IMPACT_WINDOW):
    """(peak, time) of the first impact: the largest filtered probe pressure in [arrival, arrival + window];
    (nan, nan) when the probe is never reached."""
    t, filtered = np.asarray(t, float), np.asarray(filtered, float)
    if not np.isfinite(arrival):
        return float("nan"), float("nan")
    w = (t >= arrival) & (t <= arrival + window)
    if not w.any():
        return float("nan"), float("nan")
    k = int(np.argmax(np.where(w, filtered, -np.inf)))
    return float(filtered[k]), float(t[k])


def _fluid(snap):
    return (snap["kind"] == FLUID) & snap["active"]


def surge_front(snap, l0, re_n, min_neighbours=3):
    """Largest x among fluid particles within 2 l0 of the floor that have at least
    `min_neighbours` fluid neighbours within re_n (lone droplets do not count)."""
    f = _fluid(snap)
    x = snap["x"][f]
    near = np.nonzero(x[:, 1] < 2 * l0)[0]
    if len(near) == 0:
        return float("nan")
    best = -np.inf
    for i in near[np.argsort(-x[near, 0])]:
        if _has_neighbours(x, i, re_n, min_neighbours):
            best = x[i, 0]
            break
    return float(best)


def _has_neighbours(x, i, re_n, k):
    """Whether particle i of x has at least k others within re_n (water, not a lone drop)."""
    d = np.linalg.norm(x - x[i], axis=1)
    return ((d < re_n) & (d > 0)).sum() >= k


def touches_wall(snap, l0, re_n, x_wall, min_neighbours=3):
    """Whether a fluid particle with at least `min_neighbours` fluid neighbours within re_n (water, not a lone
    drop) lies within 2 l0 of the wall x = x_wall, at any height: the front has reached that wall."""
    f = _fluid(snap)
    x = snap["x"][f]
    return any(_has_neighbours(x, i, re_n, min_neighbours) for i in np.nonzero(x[:, 0] > x_wall - 2 * l0)[0])


def residual_height(snap, l0):
    """Largest y among fluid particles within 2 l0 of the back wall (x = 0)."""
    f = _fluid(snap)
    x = snap["x"][f]
    sel = x[:, 0] < 2 * l0
    return float(x[sel, 1].max()) if sel.any() else 0.0


def load_validation(directory=DATA):
    """Martin & Moyce front and residual height, Koshizuka & Oka experiment and MPS fronts."""
    import csv
    d = Path(directory)

    def rows(name):
        with open(d / name) as f:
            return [r for r in csv.reader(line for line in f if not line.startswith("#"))][1:]
    mm = rows("martin_moyce_1952_n2_2.csv")
    front = np.array([[float(r[1]), float(r[2])] for r in mm if r[0] == "front_Z"])
    height = np.array([[float(r[1]), float(r[2])] for r in mm if r[0] == "height_H"])
    ko = np.array([[float(a), float(b)] for a, b in rows("koshizuka_oka_1996_front.csv")])
    ko_mps = np.array([[float(a), float(b)] for a, b in rows("koshizuka_oka_1996_mps_front.csv")])
    return dict(mm_front=front, mm_height=height, ko_front=ko, ko_mps_front=ko_mps)


def load_buchner(directory=DATA):
    """The Zhou et al. (1999) / Buchner (2002) downstream-wall pressure: (t sqrt(g/H), p / (rho g H)) rows."""
    with open(Path(directory) / "buchner_2002_wall_pressure.csv") as f:
        lines = [ln for ln in f if ln.strip() and not ln.startswith("#")][1:]
    return np.array([[float(v) for v in ln.split(",")] for ln in lines])


LATER_FROM = 4.5      # t sqrt(g/H): the Buchner wall pressure's later maximum is the largest from here on
FIRST_WINDOW = 1.0    # t sqrt(g/H): its first peak is the largest within this after arrival


def wall_pressure_peaks(t_star, p_star, arrival_star):
    """(first peak, its t*, later maximum, its t*) of a wall-pressure series (t* = t sqrt(g/H),
    p* = p / (rho g H)): the first peak is the largest p* within FIRST_WINDOW after arrival_star, the
    later maximum the largest p* from t* = LATER_FROM on. For the experiment, arrival is where p* first
    reaches 0.1; for a run, the probe's arrival (a fluid particle within 2 l0)."""
    t_star, p_star = np.asarray(t_star, float), np.asarray(p_star, float)
    first, t_first = first_impact(t_star, p_star, arrival_star, window=FIRST_WINDOW)
    late = t_star >= LATER_FROM
    if not late.any():
        return first, t_first, float("nan"), float("nan")
    k = int(np.argmax(np.where(late, p_star, -np.inf)))
    return first, t_first, float(p_star[k]), float(t_star[k])


def front_band(T, data, widen=0.05):
    """(low, high) of the band spanned by M&M, K&O experiment and K&O MPS at time T, widened."""
    vals = [np.interp(T, *data["mm_front"].T), np.interp(T, *data["ko_front"].T),
            np.interp(T, *data["ko_mps_front"].T)]
    return min(vals) * (1 - widen), max(vals) * (1 + widen)


def dam_break_validation(solver, data, a, t_end_T=None, log=None):
    """Step an instantaneous dam-break solver, sampling the surge front at every Martin & Moyce
    time with 1.2 <= Z <= 3.5 and the residual height at the tabulated tau <= 2.
    Returns dict(front=[(T, Z, lo, hi, Z_mm, Z_ko, Z_mps)], height=[(tau, H, H_mm)])."""
    g = solver.const.gravity
    l0 = solver.l0
    fronts = [(T, "front") for T, Z in data["mm_front"] if 1.2 <= Z <= 3.5]
    heights = [(tau * np.sqrt(0.5), "height", tau) for tau, H in data["mm_height"] if tau <= 2.0]
    # common time axis: T = t sqrt(2g/a); tau = t sqrt(g/a) = T / sqrt 2
    events = sorted([(T / np.sqrt(2 * g / a), "front", T) for T, _ in fronts] +
                    [(tau / np.sqrt(g / a), "height", tau) for _, _, tau in heights])
    out_f, out_h = [], []
    mmh = dict((round(t, 6), h) for t, h in data["mm_height"])
    for t_ev, what, val in events:
        while solver.t < t_ev - 1e-12:
            solver.adapt_dt(solver.step())
        snap = solver.snapshot()
        if what == "front":
            Z = surge_front(snap, l0, solver.const.re_n) / a
            lo, hi = front_band(val, data)
            out_f.append((val, Z, lo, hi, float(np.interp(val, *data["mm_front"].T)),
                          float(np.interp(val, *data["ko_front"].T)),
                          float(np.interp(val, *data["ko_mps_front"].T))))
        else:
            H = residual_height(snap, l0) / (2 * a)
            out_h.append((val, H, mmh[round(val, 6)]))
    return dict(front=out_f, height=out_h)

"""Signals of a run's time series: the centred moving average of a probe, the differenced discharge
and the arrival at a probe."""
import numpy as np


def moving_average_t(t: np.ndarray, y: np.ndarray, window: float) -> np.ndarray:
    """Mean of y over the samples within a centred time window (samples may be unevenly spaced)."""
    t, y = np.asarray(t, float), np.asarray(y, float)
    if window <= 0 or len(y) == 0:
        return y.copy()
    c = np.concatenate([[0.0], np.cumsum(y)])
    lo = np.searchsorted(t, t - 0.5 * window * (1 + 1e-9), side="left")
    hi = np.searchsorted(t, t + 0.5 * window * (1 + 1e-9), side="right")
    return (c[hi] - c[lo]) / np.maximum(1, hi - lo)


def centred_difference(t: np.ndarray, v: np.ndarray, window: float) -> np.ndarray:
    """dV/dt by differencing V over `window` centred on each sample (one-sided at the ends)."""
    t, v = np.asarray(t, float), np.asarray(v, float)
    q = np.zeros_like(v)
    if len(t) < 2:
        return q
    lo = np.searchsorted(t, t - 0.5 * window, side="left")
    hi = np.searchsorted(t, t + 0.5 * window, side="right") - 1
    hi = np.minimum(hi, len(t) - 1)
    span = t[hi] - t[lo]
    ok = span > 0
    q[ok] = (v[hi][ok] - v[lo][ok]) / span[ok]
    return q


def arrival_time(t, dmin, threshold):
    """First time the nearest fluid particle lies within `threshold` of the probe (NaN if never)."""
    hit = np.nonzero(np.asarray(dmin) <= threshold)[0]
    return float(t[hit[0]]) if len(hit) else float("nan")

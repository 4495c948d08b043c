"""Prescribed withdrawal of the dam plate (paper eq. 9)."""
from __future__ import annotations


class DamMotion:
    """The dam moves straight down with the triangular speed profile of eq. (9):

    V_d(t) = 2 V_max t / T            for t <= T/2
           = -2 V_max t / T + 2 V_max for T/2 < t <= T
           = 0                        for t > T,      V_max = 2 ZDD / T,

    so its crest falls by exactly ZDD over T. T = 0 removes the dam at t = 0.
    """

    def __init__(self, T: float, zdd: float):
        self.T = float(T)
        self.zdd = float(zdd)
        self.vmax = 2.0 * zdd / T if T > 0 else float("inf")

    @property
    def instantaneous(self) -> bool:
        return self.T == 0.0

    def speed(self, t: float) -> float:
        """Downward speed V_d(t) [m/s]."""
        T, vm = self.T, self.vmax
        if T == 0.0 or t <= 0.0 or t > T:
            return 0.0
        if t <= 0.5 * T:
            return 2.0 * vm * t / T
        return -2.0 * vm * t / T + 2.0 * vm

    def drop(self, t: float) -> float:
        """Crest drop s(t) = integral of V_d from 0 to t [m] (exact, piecewise quadratic)."""
        T, vm = self.T, self.vmax
        if T == 0.0:
            return self.zdd if t >= 0.0 else 0.0
        if t <= 0.0:
            return 0.0
        if t <= 0.5 * T:
            return vm * t * t / T
        if t < T:
            return vm * T / 4.0 + 2.0 * vm * ((t - 0.5 * T) - (t * t - 0.25 * T * T) / (2.0 * T))
        return self.zdd

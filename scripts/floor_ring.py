"""What the fluid pressure of a collapsing column of the scale matrix is made of, step by step.

    python scripts/floor_ring.py H L/H H/l0 ['{overrides}'] [T1]

Runs the scale matrix's case (taichi_mps.apps.scales.scale_case) with the overrides, f64 on one
thread, to t sqrt(g/H) = T1 (default 1.3; the front reaches the far wall at about 2.4 for L/H = 1).
At every step it takes, in rho g H:

* the mean corrector pressure Q of the fluid particles near the reservoir floor (y < 0.08 H,
  0.2 H < x < 0.5 H). Over 0.4 <= t sqrt(g/H) <= min(T1, 1.3) it prints the rms of that mean about its
  own moving mean 0.3 wide (in t sqrt(g/H)), and the period of its largest Fourier component beside
  the column's quarter-wave period 4 H / c: the reservoir's acoustic ring;
* over every step to T1, the largest fluid Q and its 99.9th percentile, and the same for the
  equation-of-state pressure P (Q less the bulk viscosity's share kappa (P^(n+1) - P^n)), with the
  number of steps in which each exceeds 1.5 (the scale matrix's bar);
* how many fluid particles join or leave the pressure unknowns per step and per unit of
  t sqrt(g/H) (surface flags and zeroed tension both change the set).

The quasi-compressible water has a finite sound speed c (docs/pressure.md): a collapsing column
rings at its quarter-wave period, and the ring rides on the floor pressure."""
import json
import math
import sys

import numpy as np
from taichi_mps.core.backend import init_taichi
init_taichi("cpu", threads=1, precision="f64")
from taichi_mps.apps.scales import scale_case  # noqa: E402
from taichi_mps.core.kinds import FLUID  # noqa: E402
from taichi_mps.core.solver import MPSSolver  # noqa: E402

H, aspect, res = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
over = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
t1 = float(sys.argv[5]) if len(sys.argv) > 5 else 1.3
s = MPSSolver(scale_case(H, aspect, res, over))
rgh, tau = 1000.0 * 9.81 * H, math.sqrt(9.81 / H)
kind = s.kind.to_numpy()
rows = []               # (t*, floor mean Q, Q 99.9th percentile, Q largest, P 99.9th, P largest) in rho g H
changes = []            # fluid particles whose membership of the unknowns changed, per step
unknown_before = None
while s.t * tau < t1:
    s.adapt_dt(s.step())
    x = s.x.to_numpy() / H
    p = s.p.to_numpy() / rgh
    P = s.p_th.to_numpy() / rgh
    fl = (kind == FLUID) & s.active.to_numpy().astype(bool)
    floor = fl & (x[:, 1] < 0.08) & (x[:, 0] > 0.2) & (x[:, 0] < 0.5)
    unknown = fl & (s.row_of.to_numpy() >= 0)
    if unknown_before is not None:
        changes.append(int((fl & (unknown != unknown_before)).sum()))
    unknown_before = unknown
    rows.append((s.t * tau, p[floor].mean(), np.percentile(p[fl], 99.9), p[fl].max(),
                 np.percentile(P[fl], 99.9), P[fl].max()))
a = np.array(rows)
r = a[(a[:, 0] >= 0.4) & (a[:, 0] <= 1.3)]
t = r[:, 0]
dts = float(np.median(np.diff(t)))
w = max(3, int(round(0.3 / dts)))
mean = np.convolve(r[:, 1], np.ones(w) / w, mode="same")
dev = (r[:, 1] - mean)[w:-w]
y = r[:, 1] - r[:, 1].mean()
f = np.fft.rfftfreq(len(y), d=dts)
k = 1 + int(np.argmax(np.abs(np.fft.rfft(y))[1:]))
quarter = 4.0 * H / s.case.sound_speed * tau
print(f"H = {H} m, L/H = {aspect}, H/l0 = {res}, {over or 'defaults'}: floor Q {r[:, 1].mean():.3f} rho g H "
      f"(mean over t sqrt(g/H) = 0.4 ... {min(t1, 1.3)}), ring rms {np.sqrt(np.mean(dev ** 2)):.3f} rho g H, period "
      f"{1 / f[k]:.3f} (4H/c = {quarter:.3f})")
print(f"  to t sqrt(g/H) = {t1} ({len(a)} steps): largest fluid Q {a[:, 3].max():.2f} (above 1.5 in "
      f"{int((a[:, 3] > 1.5).sum())} steps), its 99.9th percentile up to {a[:, 2].max():.2f}; largest P "
      f"{a[:, 5].max():.2f} (above 1.5 in {int((a[:, 5] > 1.5).sum())} steps), its 99.9th percentile up to "
      f"{a[:, 4].max():.2f} rho g H")
print(f"  unknowns joined or left: {np.mean(changes):.1f} fluid particles per step, "
      f"{np.sum(changes) / (a[-1, 0] - a[0, 0]):.0f} per unit of t sqrt(g/H)")

"""Step by step, the largest fluid pressure of a scale-matrix run and where it comes from.

    python scripts/spike_steps.py H L/H H/l0 ['{overrides}'] [T0,T1]

Runs the scale matrix's case (taichi_mps.apps.scales.scale_case) with the overrides, f64 on one
thread, and over T0 <= t sqrt(g/H) <= T1 (default 1.0,2.3: the collapse before the front reaches
the far wall) takes at every step the fluid particle of largest pressure. It prints how many steps
have that pressure above 1.5 and 3 rho g H, the largest, and how many of those particles were
flagged surface (P = 0) at the step before: particles that have just become pressure unknowns.
For the five largest it also gives n*/n0, div u*, the nearest particle (in l0, fluid or wall) and the
equation-of-state pressure P (the corrector's Q less the bulk viscosity's share). Of the steps above
1.5 it gives where those particles were: the share within 0.05 H of the floor, the share with a
wall particle within re_n, their median x / H and the median over those steps of their fluid
neighbours' mean pressure (within re_n)."""
import json
import math
import sys

import numpy as np
from taichi_mps.core.backend import init_taichi
init_taichi("cpu", threads=1, precision="f64")
from taichi_mps.apps.scales import scale_case
from taichi_mps.core.kinds import FLUID
from taichi_mps.core.solver import MPSSolver

H, aspect, res = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
over = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
t0, t1 = (float(a) for a in (sys.argv[5] if len(sys.argv) > 5 else "1.0,2.3").split(","))
s = MPSSolver(scale_case(H, aspect, res, over))
rgh, tau = 1000.0 * 9.81 * H, math.sqrt(9.81 / H)
prev = None
rows = []       # (t*, p/rgH, flagged the step before, n*/n0, div u*)
while s.t * tau < t1:
    o = s.step()
    s.adapt_dt(o)
    surf = s.surf.to_numpy()
    if s.t * tau >= t0 and prev is not None:
        p = s.p.to_numpy()
        fl = (s.kind.to_numpy() == FLUID) & s.active.to_numpy().astype(bool)
        i = np.flatnonzero(fl)[np.argmax(p[fl])]
        x = s.x.to_numpy()
        d = np.linalg.norm(x - x[i], axis=1) / s.case.domain.l0
        d[i] = np.inf
        d[~s.active.to_numpy().astype(bool)] = np.inf
        j = int(np.argmin(d))
        near = d < s.case.model.re_n
        walls = bool((near & (s.kind.to_numpy() != FLUID)).any())
        q_nbr = float(p[near & fl].mean()) / rgh if (near & fl).any() else 0.0
        rows.append((s.t * tau, p[i] / rgh, prev[i], s.nd.to_numpy()[i] / s.const.n0, s.div.to_numpy()[i],
                     d[j], float(s.kind.to_numpy()[j] != FLUID), s.p_th.to_numpy()[i] / rgh,
                     x[i, 0] / H, x[i, 1] / H, float(walls), q_nbr))
    prev = surf.copy()
r = np.array(rows)
for bar in (1.5, 3.0):
    big = r[:, 1] > bar
    ent = big & (r[:, 2] == 1)
    print(f"steps with the largest fluid p > {bar} rho g H: {big.sum()} of {len(r)} ({100 * big.mean():.0f} %); "
          f"its particle flagged surface the step before: {ent.sum()} ({100 * ent.sum() / max(1, big.sum()):.0f} %)")
print(f"largest: {r[:, 1].max():.2f} rho g H")
for q in r[np.argsort(-r[:, 1])[:5]]:
    print(f"  t sqrt(g/H) = {q[0]:.3f}: {q[1]:.2f} rho g H, flagged before: {int(q[2])}, n*/n0 = {q[3]:.3f}, "
          f"div u* = {q[4]:.1f} 1/s, nearest {q[5]:.2f} l0 ({'wall' if q[6] else 'fluid'}), "
          f"P of the equation of state {q[7]:.2f} rho g H")
big = r[:, 1] > 1.5
if big.any():
    print(f"of the steps > 1.5 rho g H: nearest neighbour median {np.median(r[big, 5]):.2f} l0, "
          f"closer than 0.7 l0 in {100 * np.mean(r[big, 5] < 0.7):.0f} %, a wall particle in {100 * np.mean(r[big, 6]):.0f} %")
    print(f"  where: within 0.05 H of the floor {100 * np.mean(r[big, 9] < 0.05):.0f} %, a wall particle within re_n "
          f"{100 * np.mean(r[big, 10]):.0f} %, median x {np.median(r[big, 8]):.2f} H, their fluid neighbours' mean "
          f"pressure (median) {np.median(r[big, 11]):.2f} rho g H")

"""The 3D still tank's fastest particles and the motion of one of them:
python scripts/tank_mode.py L0 END 'X,Y,Z' ['{overrides}'].

Every 0.1 s: the largest and the rms fluid speed, how many free-surface flags changed in the last
0.1 s (and in how many particles), and the three fastest particles (speed, v_y, place in units of
l0, flag, pressure). Then, for the fluid particle that starts nearest to (X, Y, Z) l0, over the
second half of the run: its height range, its pressure range, the correlation of the two, and the
strongest frequency of its vertical velocity."""
import json
import sys
from pathlib import Path

import numpy as np

from taichi_mps.core.backend import init_taichi

init_taichi("cpu", threads=1, precision="f64")
from taichi_mps.case import load_case  # noqa: E402
from taichi_mps.core.solver import MPSSolver  # noqa: E402

CASES = Path(__file__).resolve().parents[1] / "cases"
l0, tend = float(sys.argv[1]), float(sys.argv[2])
target = np.array([float(v) for v in sys.argv[3].split(",")])
over = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
over["domain.l0"] = l0
s = MPSSolver(load_case(CASES / "hydrostatic_3d.toml", over))
fl = np.nonzero(s.kind.to_numpy() == 0)[0]
x_start = s.x.to_numpy()
follow = fl[int(np.argmin(np.linalg.norm(x_start[fl] / l0 - target, axis=1)))]
prev = s.surf.to_numpy()[fl]
flips = np.zeros(len(fl), int)
series = []
nxt = 0.1
while s.t < tend - 1e-12:
    o = s.step()
    s.adapt_dt(o)
    x, v, p, surf = s.x.to_numpy(), s.v.to_numpy(), s.p.to_numpy(), s.surf.to_numpy()
    flips += surf[fl] != prev
    prev = surf[fl]
    if s.t >= tend / 2:
        series.append((s.t, x[follow, 1] / l0, v[follow, 1], p[follow]))
    if s.t >= nxt - 1e-9:
        nxt += 0.1
        sp = np.linalg.norm(v[fl], axis=1)
        print(f"t={s.t:.2f} umax={sp.max():.4f} rms={np.sqrt((sp ** 2).mean()):.4f} "
              f"flag changes {flips.sum()} in {(flips > 0).sum()} particles", flush=True)
        for k in np.argsort(sp)[::-1][:3]:
            i = fl[k]
            print(f"    {sp[k]:.4f} m/s, v_y {v[i, 1]:+.4f}, at {np.round(x[i] / l0, 2)} l0, surface {surf[i]}, "
                  f"p {p[i]:.1f} Pa")
        flips[:] = 0
a = np.array(series)
t, y, vy, p = a.T
f = np.fft.rfftfreq(len(vy), d=np.mean(np.diff(t)))
spec = np.abs(np.fft.rfft(vy - vy.mean())) ** 2
print(f"particle {follow} (starts at {np.round(x_start[follow] / l0, 2)} l0), "
      f"t = {t[0]:.2f} ... {t[-1]:.2f} s: y {y.min():.3f} ... {y.max():.3f} l0, p {p.min():.1f} ... {p.max():.1f} Pa, "
      f"corr(y, p) {np.corrcoef(y, p)[0, 1]:+.2f}, strongest frequency of v_y {f[1 + np.argmax(spec[1:])]:.2f} Hz "
      f"(sqrt(g/l0)/2pi = {np.sqrt(9.81 / l0) / (2 * np.pi):.2f} Hz)")

"""The 3D still tank's fastest particles and the motion of one of them:
python scripts/tank_mode.py L0 END 'X,Y,Z' ['{overrides}'].

Every 0.1 s: the largest and the rms fluid speed, how many free-surface flags changed in the last
0.1 s (and in how many particles; the first line counts from the first step's flags), and the
three fastest particles (speed, v_y, place in units of l0, flag, pressure). Then, for the fluid
particle that starts nearest to (X, Y, Z) l0, over the second half of the run: its height range,
its pressure range, the correlation of its pressure with its height and with its vertical velocity,
and the period of its vertical motion (twice the mean spacing of the zero crossings of v_y, on a
uniform 0.1 ms grid)."""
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
prev = None
flips = np.zeros(len(fl), int)
series = []
nxt = 0.1
while s.t < tend - 1e-12:
    o = s.step()
    s.adapt_dt(o)
    x, v, p, surf = s.x.to_numpy(), s.v.to_numpy(), s.p.to_numpy(), s.surf.to_numpy()
    if prev is not None:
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
if len(series) < 3:
    sys.exit("error: END is too short to follow the particle over the second half of the run")
t, y, vy, p = np.array(series).T
grid = np.arange(t[0], t[-1], 1e-4)
vg = np.interp(grid, t, vy)
vg -= vg.mean()
cross = grid[1:][np.diff(np.sign(vg)) != 0]
period = 2 * np.diff(cross).mean() if len(cross) > 2 else float("nan")
print(f"particle {follow} (starts at {np.round(x_start[follow] / l0, 2)} l0), t = {t[0]:.2f} ... {t[-1]:.2f} s: "
      f"y {y.min():.3f} ... {y.max():.3f} l0, p {p.min():.1f} ... {p.max():.1f} Pa, "
      f"corr(p, y) {np.corrcoef(y, p)[0, 1]:+.2f}, corr(p, v_y) {np.corrcoef(vy, p)[0, 1]:+.2f}, "
      f"period of v_y {period:.3f} s from {len(cross)} zero crossings "
      f"(2 pi sqrt(l0/g) = {2 * np.pi * np.sqrt(l0 / 9.81):.3f} s)")

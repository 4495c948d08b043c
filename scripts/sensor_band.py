"""What a wall sensor's water is made of, snapshot by snapshot: the fluid particles next to its face.

    python scripts/sensor_band.py RUN_DIR [PROBE] [T0 T1]

For a sensor probe (probes.size > 0) on a vertical tank face, takes the fluid particles within 2 l0 of
the face whose height is within the sensor's half size of its centre, at every snapshot with
T0 <= t sqrt(g/H) <= T1 (H the highest water surface at t = 0; default 2.3 ... 3.8), and prints their
count, the share with P = 0 (free surface or zeroed tension: Dirichlet particles carry no pressure),
their median number density n/n0 (from the snapshot's positions, every kind within re_n, kernel eq. 3)
and their mean P, beside the mean P of the wall particles within 2 l0 behind the same face span and the
sensor's raw reading, all in rho g H. The run needs snapshots (output.frames_every) at the times asked."""
import math
import sys

import numpy as np
from scipy.spatial import cKDTree

from taichi_mps.analysis.report import Run
from taichi_mps.core.operators import n0_lattice, weight

run = Run(sys.argv[1])
name = sys.argv[2] if len(sys.argv) > 2 else "P1"
t0, t1 = (float(sys.argv[3]), float(sys.argv[4])) if len(sys.argv) > 4 else (2.3, 3.8)
case = run.case
probe = next(p for p in case.probes if p.name == name)
if probe.size <= 0:
    sys.exit(f"probe {name} has no sensor size (probes.size = 0)")
l0, re = case.domain.l0, case.model.re_n * case.domain.l0
H = case.water_height
tau, rgh = math.sqrt(case.fluid.gravity / H), case.rho_g_h
face = probe.position[0]
side = 1.0 if face > 0.5 * case.domain.tank_length else -1.0      # +1: the wall lies at x > face
n0 = n0_lattice(case.domain.dim, re, l0)
sig_t, sig_raw = run.probe(name, filtered=False)
print(f"{name}: face x = {face} m, centre y = {probe.position[1]} m, size {probe.size} m; l0 = {l0} m, H = {H} m")
print("t√(g/H)  fluid  P=0   n/n0   fluid P  wall P  sensor raw   [P in ρgH]")
for f in run.snaps:
    z = np.load(f)
    ts = float(z["t"]) * tau
    if not t0 <= ts <= t1:
        continue
    act = z["active"] == 1
    x, kind, p = z["x"][act], z["kind"][act], z["p"][act]
    off = side * (face - x[:, 0])            # > 0 on the water's side
    span = np.abs(x[:, 1] - probe.position[1]) <= 0.5 * probe.size
    band = np.nonzero((kind == 0) & (off > 0) & (off < 2 * l0) & span)[0]
    wall = (kind == 1) & (off < 0) & (off > -2 * l0) & span
    tree = cKDTree(x)
    n = [weight(np.linalg.norm(x[[j for j in tree.query_ball_point(x[i], re) if j != i]] - x[i], axis=1), re).sum() / n0
         for i in band]
    k = min(np.searchsorted(sig_t, float(z["t"])), len(sig_t) - 1)
    tail = f"{(p[wall].mean() if wall.any() else 0) / rgh:7.3f} {sig_raw[k] / rgh:9.3f}"
    if len(band):
        print(f"{ts:7.2f} {len(band):6d} {np.mean(p[band] == 0):5.2f} {np.median(n):6.2f} {p[band].mean() / rgh:8.3f} {tail}")
    else:
        print(f"{ts:7.2f} {0:6d}     –      –        –  {tail}")

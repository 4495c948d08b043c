"""The scale matrix's pressure bound on any dam-break run: the fluid's pressure range before the front
reaches the far wall, in rho g H (H the highest water surface at t = 0).

    python scripts/bound_check.py RUN_DIR

The same rule as `taichi-mps study scales` (apps/scales.py): every snapshot before the surge front
comes within 2 l0 of the far wall, or water touches it; the bar is -0.5 ... 1.5. Works in 2D and 3D."""
import sys
from pathlib import Path

import numpy as np

from taichi_mps.analysis.measures import surge_front, touches_wall
from taichi_mps.case import load_case
from taichi_mps.core.kinds import FLUID

run = Path(sys.argv[1])
case = load_case(run / "case.toml")
l0, re_n = case.domain.l0, case.model.re_n * case.domain.l0
length = case.domain.tank_length
rgh = case.fluid.rho * case.fluid.gravity * case.water_height
pmin, pmax, p999, n, t_reach, t_last = np.inf, -np.inf, -np.inf, 0, None, None
for f in sorted((run / "snapshots").glob("*.npz")):
    z = np.load(f)
    snap = dict(x=z["x"], kind=z["kind"], active=z["active"])
    front = surge_front(snap, l0, re_n)
    if (np.isfinite(front) and front >= length - 2 * l0) or touches_wall(snap, l0, re_n, length):
        t_reach = float(z["t"])
        break
    fl = (z["kind"] == FLUID) & z["active"].astype(bool)
    p = z["p"][fl] / rgh
    pmin, pmax, p999 = min(pmin, p.min()), max(pmax, p.max()), max(p999, np.percentile(p, 99.9))
    n += 1
    t_last = float(z["t"])
ok = pmin >= -0.5 and pmax <= 1.5
print(f"{run}: {n} snapshots to t = {t_last} s (the front reaches the far wall at t = {t_reach} s); "
      f"fluid p {pmin:.2f} … {pmax:.2f} rho g H (99.9th percentile at most {p999:.2f}); "
      f"bar -0.5 … 1.5: {'met' if ok else 'not met'}")

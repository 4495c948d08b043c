"""Still tank: python scripts/tank_check.py CASE l0 END_TIME ['{overrides}'] (largest speed, |p| max, floor probe)."""
import sys, json, time, math
from pathlib import Path
CASES = Path(__file__).resolve().parents[1] / 'cases'
import numpy as np
from taichi_mps.core.backend import init_taichi
from taichi_mps.case import load_case
init_taichi("cpu", threads=1, precision="f64")
from taichi_mps.core.solver import MPSSolver
name, l0, tend = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
over = json.loads(sys.argv[4]) if len(sys.argv) > 4 else {}
over["domain.l0"] = l0
c = load_case(CASES / f"{name}.toml", over)
s = MPSSolver(c)
H = c.water[0].max[1]
nxt = 0.1; ps = []
while s.t < tend - 1e-12:
    o = s.step(); s.adapt_dt(o)
    ps.append(o["probe_p"][0])
    if s.t >= nxt - 1e-9:
        print(f"t={s.t:.2f} umax={o['umax']:.4f} pmax/rgH={o['p_abs_max']/(1000*9.81*H):.3f} floor={np.mean(ps[-100:])/(1000*9.81*H)-1:+.4f}", flush=True)
        nxt += 0.1 if tend <= 2 else 0.5

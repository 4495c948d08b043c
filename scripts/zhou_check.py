"""Compare a run of cases/zhou_dam_break_2d.toml with the Buchner (2002) wall pressure.

    python scripts/zhou_check.py RUN_DIR

Prints the first peak (the largest filtered P1 within t sqrt(g/H) = 1 after arrival) and the later
maximum (the largest from t sqrt(g/H) = 4.5 on), in rho g H, with their times, for the run and the
experiment, and their differences; and writes RUN_DIR/zhou_check.png (both series)."""
import csv
import math
import sys
from pathlib import Path

import numpy as np

from taichi_mps.case import load_case
from taichi_mps.analysis.measures import load_buchner, wall_pressure_peaks

run = Path(sys.argv[1])
case = load_case(run / "case.toml")
H = case.water[0].max[1]
rgh, tau = case.rho_g_h, math.sqrt(case.fluid.gravity / H)
rows = list(csv.reader(open(run / "probes.csv")))
d = np.array([[float(v) for v in r[:3]] for r in rows[1:]])
t, raw, filt = d[:, 0] * tau, d[:, 1] / rgh, d[:, 2] / rgh
import json
arr = json.loads((run / "summary.json").read_text())["probes"]["P1"]["arrival_time"] * tau
exp = load_buchner()
arr_e = exp[np.argmax(exp[:, 1] >= 0.1), 0]
sim = wall_pressure_peaks(t, filt, arr)
ref = wall_pressure_peaks(exp[:, 0], exp[:, 1], arr_e)
print(f"arrival t*: run {arr:.3f}, experiment {arr_e:.3f}")
for name, k in (("first peak", 0), ("later maximum", 2)):
    print(f"{name}: run {sim[k]:.3f} at t* {sim[k + 1]:.3f}; experiment {ref[k]:.3f} at t* {ref[k + 1]:.3f}; "
          f"value {100 * (sim[k] / ref[k] - 1):+.1f} %, time {100 * (sim[k + 1] / ref[k + 1] - 1):+.1f} %")
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt
fig, ax = plt.subplots(figsize=(8, 3.5))
ax.plot(t, raw, color="0.75", lw=0.5, label="run, raw")
ax.plot(t, filt, color="tab:blue", lw=1.2, label=f"run, filtered ({1000 * case.output.probe_filter:g} ms)")
ax.plot(exp[:, 0], exp[:, 1], "k.", ms=4, label="Buchner (2002), experiment")
ax.set_xlabel("t √(g/H)")
ax.set_ylabel("p / ρgH")
ax.set_xlim(0, t.max())
ax.set_ylim(-0.5, 2.0)
ax.legend(fontsize=8)
ax.set_title(f"Wall pressure 0.16 m above the floor, l0 = {case.domain.l0:g} m (H/l0 = {H / case.domain.l0:.0f})")
fig.tight_layout()
fig.savefig(run / "zhou_check.png", dpi=100)

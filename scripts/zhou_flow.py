"""Draw the flow at the far wall of a run of cases/zhou_dam_break_2d.toml as the wall pressure rises.

    python scripts/zhou_flow.py RUN_DIR OUT.png [T_STAR ...]

One panel per snapshot nearest each t sqrt(g/H) given (default 2.6, 2.8, 3.0, 3.2, 3.5, 4.0): the
fluid particles of the last 0.8 m of the tank coloured by p / rho g H, the wall face the sensor covers
marked (its centre and size from the case's first probe), and the sensor's filtered reading at that
time beside the experiment's (Buchner 2002, interpolated) in the title."""
import math
import sys
from pathlib import Path

import numpy as np

from taichi_mps.analysis.measures import load_buchner
from taichi_mps.case import load_case

run, out = Path(sys.argv[1]), Path(sys.argv[2])
wanted = [float(a) for a in sys.argv[3:]] or [2.6, 2.8, 3.0, 3.2, 3.5, 4.0]
case = load_case(run / "case.toml")
H = case.water[0].max[1]
rgh, tau = case.rho_g_h, math.sqrt(case.fluid.gravity / H)
probe = case.probes[0]
snaps = sorted((run / "snapshots").glob("*.npz"))
times = np.array([float(np.load(f)["t"]) for f in snaps]) * tau
pr = np.loadtxt(run / "probes.csv", delimiter=",", skiprows=1, usecols=(0, 2))
exp = load_buchner()

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt

cols = 3
rows = (len(wanted) + cols - 1) // cols
fig, axs = plt.subplots(rows, cols, figsize=(3.4 * cols, 3.1 * rows), squeeze=False, layout="constrained")
x_wall = case.domain.tank_length
for ax, ts in zip(axs.flat, wanted):
    k = int(np.argmin(np.abs(times - ts)))
    d = np.load(snaps[k])
    fl = (d["kind"] == 0) & (d["active"] > 0)
    x = d["x"]
    sc = ax.scatter(x[fl, 0], x[fl, 1], c=d["p"][fl] / rgh, s=2, vmin=0.0, vmax=1.0, cmap="viridis",
                    linewidths=0)
    y0, half = probe.position[1], 0.5 * probe.size
    ax.plot([x_wall, x_wall], [y0 - half, y0 + half], color="tab:red", lw=4, solid_capstyle="butt")
    sim = np.interp(times[k], pr[:, 0] * tau, pr[:, 1] / rgh)
    ref = np.interp(times[k], exp[:, 0], exp[:, 1])
    ax.set_title(f"t√(g/H) = {times[k]:.2f}\nsensor {sim:.2f} ρgH, experiment {ref:.2f}", fontsize=9)
    ax.set_xlim(x_wall - 0.8, x_wall + 0.02)
    ax.set_ylim(0.0, 0.6)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)
for ax in axs.flat[len(wanted):]:
    ax.axis("off")
fig.colorbar(sc, ax=axs, shrink=0.8, label="p / ρgH")
fig.suptitle(f"Flow at the far wall, l0 = {case.domain.l0:g} m (H/l0 = {H / case.domain.l0:.0f}); "
             f"red: the sensor's face ({probe.size:g} m)", fontsize=10)
fig.savefig(out, dpi=90)
print(out)

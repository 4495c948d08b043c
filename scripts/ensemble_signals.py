"""Filtered P1 of every completed member of one or more ensembles, with the ensemble-mean signal.

    python scripts/ensemble_signals.py OUT.png T T0 T1 ENSEMBLE_DIR[@LABEL] [ENSEMBLE_DIR[@LABEL] ...]

One panel per ensemble directory (as `taichi-mps ensemble` writes it): the members' filtered P1
between t = T0 and T1 for withdrawal time T, and their mean on a common 0.5 ms grid. Prints, per
ensemble, the mean signal's largest value, its average over the middle of the window and the rms
of the members about it there (the oscillation that the first peak rides on)."""
import sys
from pathlib import Path

import numpy as np

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from taichi_mps.analysis.report import Run  # noqa: E402
from taichi_mps.apps.ensemble import _member_key  # noqa: E402
from taichi_mps.apps.sweep import is_finished  # noqa: E402


def member_dirs(ens, T):
    """The completed member runs of withdrawal time T, named as the ensemble names them (a member
    still running, or stopped part-way and checkpointed, is left out)."""
    keys = {d: _member_key(d.name) for d in Path(ens).iterdir() if d.is_dir() and is_finished(d) and (d / "probes.csv").is_file()}
    return sorted((d for d, k in keys.items() if k is not None and k[0] != "" and float(k[0]) == T),
                  key=lambda d: keys[d][1])


def main(argv):
    if len(argv) < 6:
        print(__doc__, file=sys.stderr)
        return 2
    out, T, t0, t1 = Path(argv[1]), float(argv[2]), float(argv[3]), float(argv[4])
    specs = [a.split("@", 1) if "@" in a else [a, a] for a in argv[5:]]
    grid = np.arange(t0, t1 + 1e-12, 5e-4)
    mid = (grid >= t0 + 0.25 * (t1 - t0)) & (grid <= t0 + 0.75 * (t1 - t0))
    fig, axes = plt.subplots(1, len(specs), figsize=(4.2 * len(specs), 3.4), sharey=True, squeeze=False)
    for ax, (ens, label) in zip(axes[0], specs):
        dirs = member_dirs(ens, T)
        if not dirs:
            print(f"error: {ens}: no members with T = {T:g}", file=sys.stderr)
            return 2
        sig = []
        for d in dirs:
            run = Run(d)
            t, p = run.probe("P1", filtered=True)
            sig.append(np.interp(grid, t, p, left=0.0, right=np.nan))
            ax.plot(grid, sig[-1], lw=0.6, alpha=0.8)
        sig = np.array(sig)
        have = np.isfinite(sig).any(axis=0)     # members end at different times after their arrival
        mean = np.full(grid.shape, np.nan)
        mean[have] = np.nanmean(sig[:, have], axis=0)
        ax.plot(grid, mean, "k", lw=1.8, label="ensemble mean")
        rms = float(np.sqrt(np.nanmean((sig[:, mid] - mean[mid]) ** 2)))
        print(f"{label}: {len(dirs)} members; mean signal largest {np.nanmax(mean):.0f} Pa, "
              f"average over {grid[mid][0]:.3f}-{grid[mid][-1]:.3f} s {np.nanmean(mean[mid]):.0f} Pa, "
              f"members' rms about it {rms:.0f} Pa")
        ax.set_title(f"{label} ({len(dirs)} members)", fontsize=9)
        ax.set_xlabel("t [s]")
        ax.legend(fontsize=7, loc="lower right")
    axes[0][0].set_ylabel("filtered P1 [Pa]")
    fig.suptitle(f"P1 at the first impact, T = {T:g} s: members and their mean", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))

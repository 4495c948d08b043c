"""The instantaneous dam break against Martin & Moyce and Koshizuka & Oka at any resolution.

    python scripts/band_check.py l0 [END_TIME] ['{"model.key": value, ...}']
    python scripts/band_check.py --run RUN_DIR


Runs cases/dam_break_2d.toml at l0 (the case's adaptive dt) through the 11 Martin & Moyce front times
(1.2 <= Z <= 3.5) and the residual heights up to tau = 2, as the physics test does at l0 = 0.008, and
prints each front point with the band (Martin & Moyce / Koshizuka & Oka experiment / their MPS, widened
by 5 % each side), the largest distance from Martin & Moyce and each residual height against theirs.
Then it runs on to END_TIME (default 0.4 s) and says whether a guard stopped it.

With --run it reads a finished (or resumed) `taichi-mps run` of the case instead, from its front.csv
(the same front and residual-height rules, at every output time), interpolated linearly to the
Martin & Moyce times: for long runs at fine l0 that checkpoint and resume. Its output interval
should be 0.005 s or less (the front moves about 0.01 m in 0.005 s at a = 0.1 m)."""
import json
import sys
from pathlib import Path

from taichi_mps.core.backend import init_taichi
from taichi_mps.case import load_case
from taichi_mps.analysis.measures import dam_break_validation, load_validation

CASES = Path(__file__).resolve().parents[1] / "cases"


def report(r, l0):
    inside = 0
    worst = 0.0
    for T, Z, lo, hi, z_mm, *_ in r["front"]:
        ok = lo <= Z <= hi
        inside += ok
        worst = max(worst, abs(Z / z_mm - 1))
        print(f"T = {T:.3f}: Z = {Z:.3f}, band {lo:.3f} … {hi:.3f}, M&M {z_mm:.3f} {'in' if ok else 'OUT'}")
    for tau, H, hmm in r["height"]:
        print(f"tau = {tau:.3f}: H = {H:.3f}, M&M {hmm:.3f} ({100 * (H / hmm - 1):+.1f} %)")
    hw = max(abs(H / hmm - 1) for _, H, hmm in r["height"])
    print(f"l0 = {l0}: {inside} of {len(r['front'])} front points in the band, largest distance from M&M "
          f"{100 * worst:.1f} %; residual height within {100 * hw:.1f} %", flush=True)


def from_run(run_dir, a=0.1):
    import numpy as np
    from taichi_mps.analysis.measures import front_band
    run_dir = Path(run_dir)
    case = load_case(run_dir / "case.toml")
    g = case.fluid.gravity
    f = np.genfromtxt(run_dir / "front.csv", delimiter=",", names=True)
    data = load_validation()
    t_of_T = lambda T: T / np.sqrt(2 * g / a)
    fronts = []
    for T, Z_mm in data["mm_front"]:
        if not 1.2 <= Z_mm <= 3.5 or t_of_T(T) > f["t"][-1]:
            continue
        Z = float(np.interp(t_of_T(T), f["t"], f["front_x"])) / a
        lo, hi = front_band(T, data)
        fronts.append((T, Z, lo, hi, Z_mm))
    heights = [(tau, float(np.interp(tau / np.sqrt(g / a), f["t"], f["residual_height"])) / (2 * a), H)
               for tau, H in data["mm_height"] if tau <= 2.0 and tau / np.sqrt(g / a) <= f["t"][-1]]
    report(dict(front=fronts, height=heights), case.domain.l0)
    print(f"front.csv reaches t = {f['t'][-1]:.4f} s")


def main():
    if sys.argv[1] == "--run":
        return from_run(sys.argv[2])
    l0 = float(sys.argv[1])
    end = float(sys.argv[2]) if len(sys.argv) > 2 else 0.4
    over = json.loads(sys.argv[3]) if len(sys.argv) > 3 else {}
    over["domain.l0"] = l0
    case = load_case(CASES / "dam_break_2d.toml", over)
    init_taichi("cpu", 1, case.solver.precision)
    from taichi_mps.core.solver import MPSSolver, SimulationError
    s = MPSSolver(case)
    r = dam_break_validation(s, load_validation(), a=0.1)
    report(r, l0)
    print(f"t = {s.t:.4f} s, {s.steps} steps", flush=True)
    try:
        while s.t < end - 1e-12:
            s.adapt_dt(s.step())
        print(f"ran to t = {s.t:.4f} s ({s.steps} steps) without a guard stopping it")
    except SimulationError as e:
        print(f"stopped at t = {s.t:.4f} s: {e}")


if __name__ == "__main__":
    main()

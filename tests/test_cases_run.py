"""Every 2D case in cases/ runs to its own end time with its own settings, at a coarse l0.

The full-resolution runs are `taichi-mps run cases/NAME.toml --out runs/NAME` (docs/studies.md, the shipped cases).
Here each case keeps every setting but l0, so that the whole set runs in about two minutes."""
import json
import math
from pathlib import Path

import pytest

import taichi_mps as tm

ROOT = Path(__file__).resolve().parents[1]
# coarse l0 per 2D case: a whole number of spacings along every tank side and water block, and 15-20
# particles across the water's height
COARSE = {"dam_break_2d": 0.01, "gradual_dam_2d": 0.01, "hydrostatic_2d": 0.01, "zhou_dam_break_2d": 0.035}
CASES_2D = sorted(p.stem for p in (ROOT / "cases").glob("*.toml") if tm.load_case(p).domain.dim == 2)


def test_every_2d_case_has_a_coarse_resolution():
    assert sorted(COARSE) == CASES_2D


@pytest.mark.slow
@pytest.mark.parametrize("name", CASES_2D)
def test_shipped_case_runs_to_its_end(name, tmp_path):
    case = tm.load_case(ROOT / "cases" / f"{name}.toml", {"domain.l0": COARSE[name]})
    summary = tm.run(case, tmp_path / name, frames=False, log=lambda *a, **k: None)
    stats = (tmp_path / name / "stats.csv").read_text().splitlines()
    last = dict(zip(stats[0].split(","), stats[-1].split(",")))
    t_end = float(last[next(k for k in last if k.startswith("t"))])
    assert summary["status"] == "completed", summary.get("message")
    # reached its own end time (to within one step)
    assert t_end >= case.time.end_time - case.time.dt
    json.dumps(summary, allow_nan=False)          # strict JSON, whatever the run reached
    n_fluid = summary["n_fluid"]
    escaped = int(float(last[next(k for k in last if k.startswith("n_escaped"))]))
    active = int(float(last[next(k for k in last if k.startswith("n_fluid_active"))]))
    assert active + escaped == n_fluid            # no particle lost without being counted
    assert escaped <= 0.01 * n_fluid              # a splash, not a flow blown apart
    probes = summary["probes"]
    if case.dam is not None or name.startswith("zhou"):
        # a dam break: the water reaches the far-wall probe, and its first impact is a positive load
        p1 = probes["P1"]
        assert p1["arrival_time"] is not None and 0 < p1["arrival_time"] < case.time.end_time
        assert p1["first_peak_filtered"] > 0
    else:
        # the still tank: its floor probe reads rho g H within 5 % at this coarse l0 (the zero of
        # the pressure sits on the top particles' centres, l0/2 under the water's top: 2.5 % here)
        import numpy as np
        data = np.genfromtxt(tmp_path / name / "probes.csv", delimiter=",", names=True)
        col = [c for c in data.dtype.names if c.startswith("floor_centre") and "filtered" not in c][0]
        tcol = data.dtype.names[0]
        late = data[col][data[tcol] > case.time.end_time - 0.2]
        rho_g_h = case.fluid.rho * case.fluid.gravity * case.water_height
        assert abs(late.mean() / rho_g_h - 1) < 0.05
        assert math.isfinite(late.std())

"""The runner's outputs, refusals and failure reports; the scene-assembled stage list."""
import csv
import json

import numpy as np
import pytest

from taichi_mps.apps.cli import main
from taichi_mps.apps.runner import run_case
from taichi_mps.analysis.signals import centred_difference, moving_average_t
from taichi_mps.core.solver import MPSSolver, SimulationError

from helpers import CASES, case_file


def test_every_stage_listed_is_timed_and_the_dam_work_only_where_there_is_a_dam():
    """The stage list is the list a profiled step times: after one step every listed stage has a time > 0 and
    no other is timed. The dam's motion and the discharge ride in the predictor and the corrector of a
    scene with a dam only."""
    s = MPSSolver(case_file("hydrostatic_2d", **{"domain.l0": 0.02}))
    assert "probes" in s.stage_names
    assert "dam" not in s.stage_work["predictor"] and "discharge" not in s.stage_work["corrector"]
    g = MPSSolver(case_file("gradual_dam_2d", **{"domain.l0": 0.02}))
    assert "dam motion" in g.stage_work["predictor"] and "discharge" in g.stage_work["corrector"]
    g.step(profile=True)
    assert list(g.stage_times) == g.stage_names
    assert all(v > 0 for v in g.stage_times.values()), g.stage_times


@pytest.mark.parametrize("path", sorted(CASES.glob("*.toml")), ids=lambda p: p.name)
def test_every_case_runs_a_few_steps(path):
    from taichi_mps.case import load_case
    s = MPSSolver(load_case(path))
    n_fluid = s.counts()["n_fluid"]
    for _ in range(3):
        o = s.step()
    assert o["cg_converged"] and o["n_fluid_active"] == n_fluid
    assert 0 < o["courant"] < 0.2
    assert np.isfinite(s.p.to_numpy()).all()


def test_run_writes_every_output(tmp_path, capsys):
    out = tmp_path / "run"
    code = main(["run", str(CASES / "gradual_dam_2d.toml"), "--out", str(out), "--set", "domain.l0=0.01",
                 "--end-time", "0.01", "--frames-every", "0.005"])
    assert code == 0
    assert "stages: neighbours (binning and the neighbour list) -> predictor (viscosity, gravity, positions, dam motion)" in capsys.readouterr().out
    for f in ["case.toml", "stats.csv", "probes.csv", "discharge.csv", "summary.json"]:
        assert (out / f).is_file(), f
    assert sorted(p.name for p in (out / "frames").iterdir()) == ["000000.png", "000001.png", "000002.png"]
    snaps = sorted((out / "snapshots").iterdir())
    assert len(snaps) == 3
    z = np.load(snaps[-1])
    assert set(["t", "x", "v", "p", "kind"]) <= set(z.files) and z["x"].shape[1] == 2
    rows = list(csv.reader(open(out / "stats.csv")))
    assert rows[0][:7] == ["t", "dt", "courant", "cg_iters", "cg_residual", "cg_converged", "n_surface"]
    assert len(rows) == 1 + 100
    head = next(csv.reader(open(out / "probes.csv")))
    assert head[:5] == ["t", "P1_raw", "P1_filtered", "F1_raw", "F1_filtered"] and len(head) == 1 + 2 * 8
    assert next(csv.reader(open(out / "discharge.csv")))[:3] == ["t", "Q", "V_down"]
    def strict(c):
        raise ValueError(f"summary.json is not strict JSON: {c}")
    s = json.loads((out / "summary.json").read_text(), parse_constant=strict)
    # the water never reaches P1 in 0.01 s: its arrival and first peak are null, read back as NaN
    assert s["probes"]["P1"]["arrival_time"] is None and s["probes"]["P1"]["first_peak_filtered"] is None
    from taichi_mps.io.files import load_summary
    assert np.isnan(load_summary(out / "summary.json")["probes"]["P1"]["arrival_time"])
    for k in ["wall_time_s", "steps", "steps_per_s", "n_fluid", "n_total", "cg_iters_mean"]:
        assert k in s
    assert s["steps"] == 100 and s["status"] == "completed"
    assert set(s["probes"]["P1"]) == {"arrival_time", "peak_filtered", "peak_time", "first_peak_filtered",
                                      "first_peak_time"}
    # front.csv: one row per output; at t = 0 the front is the water's right edge (the first lattice
    # column's centre is 0.5 l0 inside the dam face x = 0.1) and the residual height its top row
    fr = list(csv.reader(open(out / "front.csv")))
    assert fr[0] == ["t", "front_x", "residual_height"] and len(fr) == 1 + 3
    assert float(fr[1][0]) == 0.0
    assert abs(float(fr[1][1]) - (0.1 - 0.005)) < 1e-9 and abs(float(fr[1][2]) - (0.2 - 0.005)) < 1e-9
    # the resolved case reads back
    from taichi_mps.case import load_case
    assert load_case(out / "case.toml").domain.l0 == 0.01


def test_run_refuses_a_non_empty_directory(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    keep = out / "precious.txt"
    keep.write_text("keep me")
    code = main(["run", str(CASES / "hydrostatic_2d.toml"), "--out", str(out), "--end-time", "0.001"])
    assert code == 2 and "--force" in capsys.readouterr().err
    assert keep.read_text() == "keep me"
    code = main(["run", str(CASES / "hydrostatic_2d.toml"), "--out", str(out), "--end-time", "0.0005",
                 "--set", "domain.l0=0.02", "--force", "--no-frames"])
    assert code == 0 and (out / "summary.json").exists()


def test_nan_stops_the_run_naming_step_stage_and_particle():
    s = MPSSolver(case_file("hydrostatic_2d", **{"domain.l0": 0.02}))
    v = s.v.to_numpy()
    v[7, 0] = np.nan
    s.v.from_numpy(v)
    s.grid.build(s.x, s.active, s.kind)
    near = set(s.grid.nbr.to_numpy()[7, :s.grid.count.to_numpy()[7]]) | {7}
    with pytest.raises(SimulationError, match=r"NaN or Inf at step 1 .*stage predictor, particle \d+") as e:
        s.step()
    assert int(str(e.value).rsplit(" ", 1)[1]) in near


def test_courant_limit_stops_with_a_clear_message(tmp_path):
    case = case_file("dam_break_2d", **{"domain.l0": 0.01, "time.courant_max": 0.001, "time.adaptive": False})
    s = run_case(case, tmp_path / "r", end_time=0.05, render=False, log=lambda *a: None)
    assert s["status"] == "failed" and "Courant number" in s["message"] and "time.courant_max" in s["message"]
    assert (tmp_path / "r" / "summary.json").exists()


def test_filters():
    y = np.array([0, 0, 3, 0, 0], float)
    np.testing.assert_allclose(moving_average_t(np.arange(5.0), y, 2.0), [0, 1, 1, 1, 0])
    # uneven samples: the window is in time, not in samples
    t = np.array([0.0, 1.0, 1.5, 2.0, 4.0])
    np.testing.assert_allclose(moving_average_t(t, np.array([1.0, 2, 3, 4, 5]), 1.0), [1, 2.5, 3, 3.5, 5])
    t = np.arange(0, 1.0001, 0.01)
    np.testing.assert_allclose(centred_difference(t, 2 * t, 0.05), 2.0, rtol=1e-9)


def test_adaptive_run_stops_when_a_step_outruns_the_courant_target():
    # the measures of a step whose Courant number is past courant_stop x courant_target (5 x 0.1):
    # stopped with the message naming both keys, before dt is touched; at 4.9 x it goes on, with
    # dt = courant_target l0 / u_max
    s = MPSSolver(case_file("dam_break_2d", **{"domain.l0": 0.02, "time.adaptive": True}))
    o = dict(t=0.01, nd_mean=1.0, n_escaped=0, p_abs_max=1e3, umax=0.0, courant=0.0)
    s.adapt_dt(o)
    dt0 = s.dt
    with pytest.raises(SimulationError, match=r"Courant number 0\.51 .*time\.courant_stop = 5 times "
                                              r"time\.courant_target = 0\.1: the flow outran"):
        s.adapt_dt(dict(o, umax=0.51 * 0.02 / dt0, courant=0.51))
    assert s.dt == dt0
    s.adapt_dt(dict(o, umax=0.49 * 0.02 / dt0, courant=0.49))
    assert s.dt == pytest.approx(0.1 * 0.02 / (0.49 * 0.02 / dt0))


def test_adaptive_dt_follows_the_courant_target(tmp_path):
    # dt_{k+1} = min(dt0, C_target l0 / u_max,k): the Courant number of each step stays near the
    # target (u_max changes little within one step of a dam break); dt falls below dt0 as the flow speeds up
    case = case_file("dam_break_2d", **{"domain.l0": 0.01, "time.adaptive": True, "time.courant_target": 0.02,
                                         "time.dt": 2e-4})
    s = run_case(case, tmp_path / "r", end_time=0.2, render=False, log=lambda *a: None)
    assert s["status"] == "completed"
    with open(tmp_path / "r" / "stats.csv") as f:
        rows = list(csv.DictReader(f))
    dt = np.array([float(r["dt"]) for r in rows])
    c = np.array([float(r["courant"]) for r in rows])
    assert dt.max() <= 2e-4 and dt.min() < 1e-4
    slow = dt < 2e-4
    assert np.all(c[slow] < 0.02 * 1.2), c[slow].max()


def test_a_speed_guard_names_a_pressure_runaway_as_the_cause():
    """When a speed guard trips while the largest |p| is past 10 rho g H, the message reports the
    pressure (in rho g H, with the particle and its place), not the Courant number and a smaller dt."""
    import re
    import numpy as np
    import pytest
    from helpers import case_file
    from taichi_mps.core.solver import MPSSolver, SimulationError
    s = MPSSolver(case_file("dam_break_2d", **{"domain.l0": 0.01, "time.adaptive": False}))   # the fixed-dt guard
    rgh = 1000.0 * 9.81 * 0.2
    o = s.step()
    o = dict(o, courant=0.5, umax=0.5 * s.l0 / s.dt)
    with pytest.raises(SimulationError, match=r"Courant number 0\.500 exceeds"):
        s.adapt_dt(dict(o, p_abs_max=5 * rgh))
    p = s.p.to_numpy()
    k = int(np.flatnonzero(s.parts.kind == 0)[7])
    p[k] = 42.0 * rgh
    s.p.from_numpy(p)
    with pytest.raises(SimulationError) as e:
        s.adapt_dt(dict(o, p_abs_max=42.0 * rgh))
    msg = str(e.value)
    assert "pressure ran away" in msg and "42 rho g H" in msg and f"fluid particle {k}" in msg
    assert "reduce time.dt" not in msg
    x = s.x.to_numpy()[k]
    assert re.search(rf"at \({x[0]:.4g}, {x[1]:.4g}\) m", msg)


@pytest.mark.parametrize("dim", [2, 3])
def test_a_sensor_probe_averages_the_wall_face_it_covers(dim):
    """probes.size = s: the mean pressure over the face segment (2D) or disc (3D) of diameter s, weighted
    by W(distance from the face, re_n), over fluid and wall particles (dummies left out). Against a
    brute-force sum of the same rule over all particles, for a pressure field that varies in every
    direction (round-off only); and not the kernel mean around the point, which takes in the floor."""
    import numpy as np
    from taichi_mps.case import case_from_dict
    from taichi_mps.core.kinds import DUMMY
    from taichi_mps.core.solver import MPSSolver, N_STATS
    l0 = 0.01
    pos = [0.4, 0.03] + ([0.05] if dim == 3 else [])
    d = {"domain": {"dim": dim, "l0": l0}, "water": [{"min": [0.2, 0.0] + ([0.0] if dim == 3 else []),
                                                      "max": [0.4, 0.1] + ([0.1] if dim == 3 else [])}],
         "probes": [{"name": "S", "position": pos, "size": 0.04}, {"name": "K", "position": pos}]}
    s = MPSSolver(case_from_dict(d))
    x = s.parts.x
    p = 1000.0 + 300.0 * x[:, 0] - 2000.0 * x[:, 1] + (50.0 * x[:, 2] if dim == 3 else 0.0) + 4e5 * (x[:, 1] - 0.03) ** 2
    s.p.from_numpy(p)
    s.grid.build(s.x, s.active, s.kind)
    s.probes()
    got = s.stats.to_numpy()[N_STATS:N_STATS + 2]
    keep = s.parts.kind != DUMMY
    dn = np.abs(x[:, 0] - 0.4)
    off = x - np.array(pos)
    off[:, 0] = 0.0
    sel = keep & (dn < s.const.re_n) & (np.linalg.norm(off, axis=1) <= 0.02)
    w = s.const.re_n / (0.85 * dn[sel] + 0.15 * s.const.re_n) - 1.0
    ref = np.sum(w * p[sel]) / np.sum(w)
    assert abs(got[0] - ref) <= 1e-9 * abs(ref)
    assert abs(got[1] - got[0]) > 1.0          # the kernel mean differs (it takes in other particles)


def test_a_sensor_off_every_tank_face_is_refused():
    import pytest
    from taichi_mps.case import CaseError, case_from_dict
    d = {"domain": {"dim": 2, "l0": 0.01}, "water": [{"min": [0.0, 0.0], "max": [0.1, 0.1]}],
         "probes": [{"name": "S", "position": [0.3, 0.03], "size": 0.02}]}
    with pytest.raises(CaseError, match=r"probes\[0\]\.size = 0\.02: a sensor needs its position on a tank face"):
        case_from_dict(d)


def test_progress_off_a_terminal_prints_a_line_every_interval_with_an_eta_from_recent_throughput():
    import io
    from taichi_mps.apps.runner import Progress
    buf = io.StringIO()                      # not a terminal
    p = Progress(1.0, stream=buf, every=3600.0)
    p.update(0.1, 10)                        # within the interval: nothing
    assert buf.getvalue() == ""
    p.update(0.5, 50, force=True)
    p.last -= 2.0                            # two wall seconds later, 0.1 s of simulated time more
    p.update(0.6, 60, force=True)
    lines = buf.getvalue().splitlines()
    assert len(lines) == 2 and lines[0].startswith("t = 0.5000/1 s (50 %), 50 steps")
    eta = float(lines[1].rsplit("ETA", 1)[1].split()[0])
    assert abs(eta - 0.4 / (0.1 / 2.0)) <= 1.0        # 0.4 s left at 0.05 simulated s per wall s: 8 s


@pytest.mark.parametrize("precision, rtol", [("f64", 1e-12), ("f32", 1e-6)])
def test_probe_arrival_distance_counts_only_fluid_off_the_free_surface(precision, rtol):
    """The arrival distance of a probe is that of the nearest fluid particle that is not on the free surface
    (a body of water, not the spray or film ahead of it): against a brute-force minimum over the step's
    particles, exact. The probe sits on the block's top row, so the nearest fluid particle of any kind is
    nearer (the surface row) and the test tells the two rules apart."""
    from taichi_mps.core.solver import MPSSolver
    from taichi_mps.case import case_from_dict
    case = case_from_dict({"domain": {"dim": 2, "l0": 0.01}, "water": [{"min": [0.1, 0.0], "max": [0.3, 0.1]}],
                           "probes": [{"name": "A", "position": [0.205, 0.095]}],
                           "solver": {"precision": precision, "cg_tol": 1e-10 if precision == "f64" else 1e-6}})
    s = MPSSolver(case)
    o = s.step()
    x, kind, surf = s.x.to_numpy(), s.kind.to_numpy(), s.surf.to_numpy()
    d = np.linalg.norm(x - np.array([0.205, 0.095]), axis=1)
    fluid = kind == 0
    assert d[fluid].min() < 0.002 and surf[fluid & (d < 0.002)].all()     # the nearest is a surface particle
    expect = d[fluid & (surf == 0)].min()
    assert expect > 0.005
    # f64: the kernel's distance and numpy's agree to 1e-12; f32: the positions and the distance are f32
    # (epsilon 6e-8) and numpy recomputes from them in f64, so 1e-6 holds with margin
    assert o["probe_dmin"][0] == pytest.approx(expect, rel=rtol)


def test_python_api_runs_and_steps_a_case_in_a_fresh_interpreter(tmp_path):
    """import taichi_mps as tm: tm.load_case, tm.run (the run command's outputs) and tm.Solver (stepping), with no
    backend chosen first (the CPU is started in the case's precision). Run in a fresh interpreter, since the
    backend is process-wide."""
    import subprocess
    import sys
    code = f"""
import json, taichi_mps as tm
case = tm.load_case({str(CASES / 'dam_break_2d.toml')!r}, {{"domain.l0": 0.01}})
s = tm.run(case, {str(tmp_path / 'r')!r}, end_time=0.01, frames=False, log=lambda *a: None)
sim = tm.Solver(case)
for _ in range(3):
    o = sim.step()
print(json.dumps(dict(status=s["status"], t=sim.t, steps=sim.steps, n=int(sim.x.to_numpy().shape[0]))))
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    r = json.loads(p.stdout.strip().splitlines()[-1])
    assert r["status"] == "completed" and r["steps"] == 3 and r["t"] == pytest.approx(3e-4)
    assert (tmp_path / "r" / "summary.json").is_file() and (tmp_path / "r" / "probes.csv").is_file()

"""Sweeps: separate processes per run, failures isolated, finished runs skipped, Dask = local."""
import json
import subprocess
import sys

import pytest

from taichi_mps.case import CaseError
from taichi_mps.apps.sweep import parse_params, plan, sweep

from helpers import CASES

GRADUAL = CASES / "gradual_dam_2d.toml"
TINY = ["domain.l0=0.01", "output.frames_every=0.005"]   # 200 fluid particles


def _read(run_dir):
    return {name: (run_dir / name).read_text() for name in ("probes.csv", "discharge.csv", "stats.csv")}


def test_parse_params_and_plan(tmp_path):
    params = parse_params(["dam.T=0,0.2", "fluid.nu=1e-6"])
    assert params == [("dam.T", ["0", "0.2"]), ("fluid.nu", ["1e-6"])]
    runs = plan(GRADUAL, params, tmp_path)
    assert [r["name"] for r in runs] == ["dam.T=0,fluid.nu=1e-6", "dam.T=0.2,fluid.nu=1e-6"]


def test_bad_sweep_value_stops_before_any_run(tmp_path):
    with pytest.raises(CaseError, match="dam.T"):
        plan(GRADUAL, parse_params(["dam.T=0.2,-1"]), tmp_path)
    r = subprocess.run([sys.executable, "-m", "taichi_mps", "sweep", str(GRADUAL), "--param", "dam.T=0.2,-1",
                        "--out", str(tmp_path / "s")], capture_output=True, text=True)
    assert r.returncode == 2
    assert "dam.T" in r.stderr and "-1" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "s").exists()


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    res = sweep(GRADUAL, parse_params(["dam.T=0,0.2"]), out, workers=2, end_time=0.05, no_frames=True,
                fixed=TINY, log=lambda *a: None)
    return out, res


def test_local_sweep_writes_one_run_directory_per_value(local_sweep):
    out, res = local_sweep
    assert [r["status"] for r in res] == ["completed", "completed"]
    for name in ("dam.T=0", "dam.T=0.2"):
        s = json.loads((out / name / "summary.json").read_text())
        assert s["status"] == "completed" and s["t_end"] == pytest.approx(0.05)
    idx = json.loads((out / "sweep.json").read_text())
    assert [r["name"] for r in idx["runs"]] == ["dam.T=0", "dam.T=0.2"]
    # the two runs differ (the dam is gone at t = 0 in one, standing in the other)
    assert _read(out / "dam.T=0")["stats.csv"] != _read(out / "dam.T=0.2")["stats.csv"]


def test_rerun_skips_finished_runs(local_sweep):
    out, _ = local_sweep
    before = (out / "dam.T=0" / "summary.json").stat().st_mtime_ns
    msgs = []
    res = sweep(GRADUAL, parse_params(["dam.T=0,0.2"]), out, workers=2, end_time=0.05, no_frames=True,
                fixed=TINY, log=msgs.append)
    assert all(r.get("skipped") for r in res)
    assert (out / "dam.T=0" / "summary.json").stat().st_mtime_ns == before
    assert any("0 to do" in m for m in msgs)


def test_a_finished_run_of_another_case_is_neither_reused_nor_overwritten(local_sweep):
    # the same sweep with another model setting: the finished runs in --out are not its runs, so it
    # stops before any work, naming the directory and the setting, and leaves them as they are
    out, _ = local_sweep
    before = (out / "dam.T=0" / "summary.json").stat().st_mtime_ns
    with pytest.raises(CaseError, match=r"dam.T=0 holds a finished run of another case .*gamma"):
        sweep(GRADUAL, parse_params(["dam.T=0,0.2"]), out, workers=2, end_time=0.05, no_frames=True,
              fixed=TINY + ["model.gamma=0.002"], log=lambda *a: None)
    assert (out / "dam.T=0" / "summary.json").stat().st_mtime_ns == before


def test_a_failing_run_is_reported_and_the_others_go_on(tmp_path):
    # courant_target = 1e-9 with adaptive dt: no dt above dt_min meets it, so the run stops at once
    res = sweep(GRADUAL, parse_params(["time.courant_target=1e-9,0.1"]), tmp_path, workers=1, end_time=0.005,
                no_frames=True, fixed=TINY, log=lambda *a: None)
    bad, good = res
    assert bad["status"] == "failed" and "dt_min" in bad["error"]
    assert good["status"] == "completed"


def test_dask_local_cluster_gives_the_same_results_as_local_processes(local_sweep, tmp_path):
    distributed = pytest.importorskip("distributed")
    out_local, _ = local_sweep
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        res = sweep(GRADUAL, parse_params(["dam.T=0,0.2"]), tmp_path, scheduler=client, end_time=0.05,
                    no_frames=True, fixed=TINY, log=lambda *a: None)
    assert [r["status"] for r in res] == ["completed", "completed"]
    for name in ("dam.T=0", "dam.T=0.2"):
        a, b = _read(out_local / name), _read(tmp_path / name)
        assert a["probes.csv"] == b["probes.csv"]
        assert a["discharge.csv"] == b["discharge.csv"]
        # stats.csv: identical physics columns (wall-clock free)
        assert a["stats.csv"] == b["stats.csv"]


def test_rerun_resumes_a_checkpointed_unfinished_run(local_sweep, tmp_path):
    # a run stopped part-way (its summary says 'interrupted') with a checkpoint is resumed, not restarted,
    # and ends equal to the uninterrupted run of the local sweep
    from taichi_mps.apps.runner import run_case
    from helpers import case_file
    out_local, _ = local_sweep
    d = tmp_path / "dam.T=0.2"
    case = case_file("gradual_dam_2d", **{"domain.l0": 0.01, "output.frames_every": 0.005, "dam.T": 0.2})
    s = run_case(case, d, end_time=0.03, render=False, log=lambda *a: None, checkpoint_every=0.01)
    doc = json.loads((d / "summary.json").read_text())
    doc["status"] = "interrupted"
    (d / "summary.json").write_text(json.dumps(doc))
    res = sweep(GRADUAL, parse_params(["dam.T=0.2"]), tmp_path, end_time=0.05, no_frames=True, fixed=TINY,
                log=lambda *a: None)
    assert res[0]["status"] == "completed" and s["steps"] == 300
    assert "resume" in (tmp_path / "dam.T=0.2.log").read_text().splitlines()[0]
    assert _read(out_local / "dam.T=0.2")["probes.csv"] == _read(d)["probes.csv"]


def test_a_checkpointed_run_of_another_case_is_kept_not_overwritten(tmp_path):
    """A run directory whose checkpoint is of another case (here dam.T = 0.4 where the sweep asks for
    0.2) is reported and left as it was, byte for byte: it is neither resumed nor restarted. A
    case.toml written before a setting existed (the line removed) still matches at its default, and one
    that spells out the derived gradient radius matches the 0 that stands for it."""
    from taichi_mps.apps.sweep import case_difference
    from taichi_mps.case import case_to_toml
    from helpers import case_file
    d = tmp_path / "dam.T=0.2"
    d.mkdir()
    other = case_file("gradual_dam_2d", **{"domain.l0": 0.01, "dam.T": 0.4})
    (d / "case.toml").write_text(case_to_toml(other))
    (d / "checkpoint.npz").write_bytes(b"a checkpoint")
    files = lambda: {f.name: f.read_bytes() for f in d.iterdir()}   # noqa: E731
    before = files()
    res = sweep(GRADUAL, parse_params(["dam.T=0.2"]), tmp_path, no_frames=True, fixed=["domain.l0=0.01"],
                log=lambda *a: None)
    assert res[0]["status"] == "failed"
    assert "holds a checkpoint of another case" in res[0]["error"] and "T = 0.4" in res[0]["error"]
    assert files() == before
    same = case_file("gradual_dam_2d", **{"domain.l0": 0.01, "dam.T": 0.2})
    text = "\n".join(ln for ln in case_to_toml(same).splitlines() if not ln.startswith("loops ="))
    assert "loops" not in text and same.solver.loops == "auto"
    (d / "case.toml").write_text(text)
    spec = dict(case=str(GRADUAL), sets=["domain.l0=0.01", "dam.T=0.2"])
    assert case_difference(d, spec) is None
    assert "l0" in case_difference(d, dict(spec, sets=["domain.l0=0.02", "dam.T=0.2"]))
    # model.re_grad = 0 stands for the dimension's radius: a case.toml that spells out 2.3 (the 2D
    # radius) is the same case in 2D; 2.48 (the 3D one) is another
    assert same.model.re_grad == 0 and same.re_grad == 2.3
    (d / "case.toml").write_text(text.replace("re_grad = 0.0", "re_grad = 2.3"))
    assert "re_grad = 2.3" in (d / "case.toml").read_text()
    assert case_difference(d, spec) is None
    (d / "case.toml").write_text(text.replace("re_grad = 0.0", "re_grad = 2.48"))
    assert "re_grad" in case_difference(d, spec)


def test_ensemble_runs_jittered_members_and_tabulates_arrival_and_first_peak(tmp_path):
    """Two members of the coarse gradual break (l0 = 0.01), each ending 0.02 s after the water reaches P1
    (time.stop_after_arrival): one ensemble.csv row per member with its arrival and first peak (as
    summary.json gives them), members that differ only in water.seed, and ENSEMBLE.md."""
    import csv
    import json
    from taichi_mps.apps.cli import main
    out = tmp_path / "ens"
    code = main(["ensemble", str(CASES / "gradual_dam_2d.toml"), "--members", "2", "--param", "dam.T=0.2",
                 "--out", str(out), "--jitter", "1e-3", "--workers", "2", "--set", "domain.l0=0.01",
                 "--set", "time.stop_after_arrival=0.02"])
    assert code == 0
    rows = list(csv.DictReader(open(out / "ensemble.csv")))
    assert [(r["T"], r["member"]) for r in rows] == [("0.2", "0"), ("0.2", "1")]
    for r in rows:
        run = out / f"dam.T=0.2,water.seed={r['member']}"
        s = json.loads((run / "summary.json").read_text())
        p1 = s["probes"]["P1"]
        assert float(r["arrival_s"]) == pytest.approx(p1["arrival_time"], rel=1e-5)
        assert float(r["first_peak_Pa"]) == pytest.approx(p1["first_peak_filtered"], rel=1e-5)
        # ended 0.02 s after arrival, to within one step
        assert -1e-9 <= s["t_end"] - (p1["arrival_time"] + 0.02) < 1.01e-4
        case = (run / "case.toml").read_text()
        assert "jitter = 0.001" in case and f"seed = {r['member']}" in case
    assert "| 0.2 | 2 |" in (out / "ENSEMBLE.md").read_text()
    # a second call into the same directory (another withdrawal time) adds its member to the table
    code = main(["ensemble", str(CASES / "gradual_dam_2d.toml"), "--members", "1", "--param", "dam.T=0.3",
                 "--out", str(out), "--jitter", "1e-3", "--set", "domain.l0=0.01",
                 "--set", "time.stop_after_arrival=0.02"])
    assert code == 0
    rows = list(csv.DictReader(open(out / "ensemble.csv")))
    assert [(r["T"], r["member"]) for r in rows] == [("0.2", "0"), ("0.2", "1"), ("0.3", "0")]


def test_ensemble_refuses_an_unknown_probe_before_any_run(tmp_path, capsys):
    from taichi_mps.apps.cli import main
    out = tmp_path / "ens"
    code = main(["ensemble", str(CASES / "gradual_dam_2d.toml"), "--members", "2", "--out", str(out),
                 "--probe", "nope"])
    assert code == 2
    assert "--probe nope: the case has no probe of that name (it has P1, " in capsys.readouterr().err
    assert not out.exists()


def test_the_job_launcher_runs_every_item_once_on_local_workers():
    from taichi_mps.apps.jobs import each_completed
    got = list(each_completed(lambda x: x * x, [1, 2, 3, 4], workers=2))
    assert sorted(got) == [(1, 1), (2, 4), (3, 9), (4, 16)]
    assert list(each_completed(lambda x: x, [], workers=2)) == []

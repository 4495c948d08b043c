"""The accuracy study's plan, Pareto front, recommendation and outputs; the benchmark suite's
table, speed-ups and command-line refusals."""
import json

import numpy as np
import pytest

from helpers import CASES, case_file
from taichi_mps.apps import study
from taichi_mps.apps.bench import speedups, suite_table
from taichi_mps.apps.cli import main


def test_accuracy_plan_covers_the_grid_but_not_f32_below_its_reach():
    c = study.configurations()
    assert ("dam_break", 0.001, "f64", 1e-8) in c and ("hydrostatic", 0.008, "f32", 1e-4) in c
    assert not any(p == "f32" and t < 1e-6 for _, _, p, t in c)
    # 2 scenes x 4 l0 x (3 f64 + 2 f32 tolerances)
    assert len(c) == 2 * 4 * 5 and len(set(c)) == len(c)


def test_pareto_front_keeps_only_undominated_points():
    times = [1.0, 2.0, 3.0, 1.5, 4.0]
    errs = [0.5, 0.2, 0.3, 0.6, 0.1]
    assert study.pareto(times, errs) == [0, 1, 4]


def _row(scene, l0, prec, tol, loop, **err):
    r = dict(scene=scene, l0=l0, precision=prec, tol=tol, status="completed", message="", n_total=100,
             steps=10, wall_s=loop + 1, first_step_s=1.0, loop_s=loop)
    r.update(err)
    return r


def test_recommendation_is_the_fastest_run_as_accurate_as_the_reference():
    rows = [_row("hydrostatic", 0.004, "f64", 1e-8, 10.0, floor_p_err=0.010),
            _row("hydrostatic", 0.004, "f64", 1e-6, 7.0, floor_p_err=0.0105),
            _row("hydrostatic", 0.004, "f32", 1e-4, 3.0, floor_p_err=0.030),   # too inaccurate
            _row("hydrostatic", 0.004, "f32", 1e-6, 5.0, floor_p_err=0.0108)]
    rec = study.recommend(rows, "floor_p_err")
    assert rec[0.004]["precision"] == "f32" and rec[0.004]["tol"] == 1e-6


def test_accuracy_outputs_from_synthetic_results(tmp_path):
    rows = [_row("dam_break", 0.008, "f64", 1e-8, 4.0, front_mm_mean=0.12, front_mm_max=0.17, front_mps_mean=0.02,
                 front_mps_max=0.038, height_max=0.034),
            _row("hydrostatic", 0.008, "f64", 1e-8, 9.0, floor_p_err=0.0026, p_noise=0.04),
            dict(scene="hydrostatic", l0=0.004, precision="f64", tol=1e-8, status="stopped",
                 message="NaN or Inf at step 3", wall_s=1.0)]
    study.write_accuracy(rows, tmp_path, workers=2, runs_dir=tmp_path / "runs_here")
    csv = (tmp_path / "accuracy.csv").read_text().splitlines()
    assert csv[0].startswith("scene,l0,precision,tol,status")
    assert len(csv) == 4 and any("0.0026" in line for line in csv)
    md = (tmp_path / "ACCURACY.md").read_text()
    assert "12.0 % / 17.0 %" in md and "0.26 %" in md and "stopped: NaN or Inf at step 3" in md
    assert "**l0 = 0.008**" in md and (tmp_path / "accuracy.png").stat().st_size > 10_000
    # the header names the folders it was made from, not fixed ones
    assert f"--out {tmp_path} --runs {tmp_path / 'runs_here'}`" in md


def test_still_tank_measure_reports_its_window_mean_against_rho_g_h():
    """A short still-tank measure at a coarse l0: the run reaches its end and the floor pressure
    it reports is the mean of the probe series over the window (at 0.03 s the column is still
    settling, so only the bookkeeping is checked: reference rho g H = 1962 Pa, finite noise)."""
    case = case_file("hydrostatic_2d", **{"domain.l0": 0.02, "time.end_time": 0.03})
    r = study.measure_hydrostatic(case, 0.03)
    assert r["t_end"] >= 0.03 - 1e-9 and r["steps"] == 300
    assert r["floor_p_ref"] == pytest.approx(1000 * 9.81 * 0.2)
    assert np.isfinite(r["floor_p_mean"]) and r["p_noise"] >= 0
    assert r["floor_p_err"] == pytest.approx(abs(r["floor_p_mean"] - r["floor_p_ref"]) / r["floor_p_ref"])


def test_suite_table_and_thread_speedup():
    base = dict(n_total=7832, cg_tol=1e-8, cg_iters_per_step=42.0, us_per_particle_step=1.6,
                stage_ms={"ppe_solve": 6.0}, peak_rss_mb=150.0, compile_s=2.0)
    runs = [dict(base, name="gradual_2d_l0.002", precision="f64", threads=1, median_ms_per_step=14.0),
            dict(base, name="gradual_2d_l0.002", precision="f64", threads=2, median_ms_per_step=10.0)]
    sp = speedups(runs)
    assert sp == {"gradual_2d_l0.002 f64": pytest.approx(1.4)}
    t = suite_table(dict(runs=runs, startup={"warm": dict(startup_s=2.5, compile_s=0.1)},
                         speedup_1_to_2_threads=sp))
    assert "| gradual_2d_l0.002 | 7832 | f64 (tol 1e-08) | 2 | 10.00 |" in t
    assert "warm compile cache: 2.50 s" in t and "1.40x" in t


def test_suite_configurations_run_the_multigrid_beside_jacobi_on_a_gpu():
    from taichi_mps.apps.bench import configurations
    assert configurations("cpu") == [(1, "f64", None), (2, "f64", None), (1, "f32", None), (2, "f32", None),
                                     (1, "f64", "dilu"), (2, "f64", "dilu")]
    gpu = configurations("cuda")
    assert sorted((p, pre) for _, p, pre in gpu) == [("f32", "jacobi"), ("f32", "mg"), ("f64", "jacobi"),
                                                     ("f64", "mg")]
    assert all(t is None for t, _, _ in gpu)
    runs = [dict(name="a", precision="f64", threads=1, preconditioner="mg", median_ms_per_step=10.0),
            dict(name="a", precision="f64", threads=1, preconditioner="ssor", median_ms_per_step=99.0),
            dict(name="a", precision="f64", threads=2, preconditioner="mg", median_ms_per_step=5.0)]
    assert speedups(runs) == {"a f64": pytest.approx(2.0)}      # the same preconditioner's 1-thread run
    asked = [dict(r, overrides=['solver.preconditioner="dilu"'], preconditioner="dilu", median_ms_per_step=m)
             for r, m in ((runs[0], 8.0), (runs[2], 6.0))]
    assert speedups(runs + asked) == {"a f64": pytest.approx(2.0), "a f64 dilu": pytest.approx(8.0 / 6.0)}


def test_bench_command_line_refusals(capsys):
    assert main(["bench", "--suite", str(CASES / "hydrostatic_2d.toml")]) == 2
    assert "takes no case file" in capsys.readouterr().err
    assert main(["bench"]) == 2
    assert "needs a case file" in capsys.readouterr().err
    assert main(["bench", "--suite", "--roofline"]) == 2
    assert "takes a case file, not --suite" in capsys.readouterr().err
    assert main(["bench", "--suite", "--only", "nosuch"]) == 2
    assert "expected one of" in capsys.readouterr().err
    assert main(["study", "accuracy", "--out", "x", "--cases", "/nonexistent"]) == 2
    assert "no dam_break_2d.toml there" in capsys.readouterr().err


def test_the_suite_reuses_its_scratch_json_for_every_configuration(monkeypatch):
    """Each of the suite's configurations is a `bench --json` child writing one scratch file; the
    children after the first find it there and must be allowed to replace it. Here each child is the
    real command line in-process, with the backend and the timing replaced by stand-ins."""
    import subprocess
    import taichi_mps.apps.bench as bench_mod
    import taichi_mps.apps.cli as cli
    from taichi_mps.apps.bench import SUITE, run_suite
    monkeypatch.setattr(cli, "start_backend", lambda arch, threads, case: case)
    fake = dict(median_ms_per_step=1.0, us_per_particle_step=0.1, cg_iters_per_step=10.0, compile_s=0.5,
                peak_rss_mb=100.0, startup_s=1.0, first_step_s=0.6)
    monkeypatch.setattr(bench_mod, "bench", lambda case, **k: dict(fake, precision=case.solver.precision,
                                                                   threads=k.get("threads")))
    monkeypatch.setattr(bench_mod, "print_bench", lambda r: None)
    codes = []

    def child(cmd, env=None):
        argv = [str(c) for c in cmd[3:]]                       # after python -m taichi_mps
        codes.append(cli.main(argv))
        return subprocess.CompletedProcess(cmd, codes[-1], "", "refused" if codes[-1] else "")

    monkeypatch.setattr(bench_mod, "run_captured", child)
    res = run_suite(CASES, only=[SUITE[0][0]], log=lambda m: None)
    assert len(codes) == 6 + 2 and set(codes) == {0}           # 6 configurations, then cold and warm start-up
    assert len(res["runs"]) == 6 and set(res["startup"]) == {"cold", "warm"}


def test_stability_study_classifies_outcomes(tmp_path, monkeypatch):
    """Two tiny cases through the real runner: a short still tank ends 'stable'; a viscosity above
    the explicit limit with a fixed dt is refused before any work and ends 'stopped' with the
    message saying what to change. The table and plots are written."""
    monkeypatch.setattr(study, "STABILITY_CASES", [
        ("rest_short", "hydrostatic_2d.toml", ["domain.l0=0.02", "time.end_time=0.02"], "still tank"),
        ("nu_stiff", "hydrostatic_2d.toml", ["domain.l0=0.02", "time.end_time=0.02", "fluid.nu=1.0"], "stiff nu"),
        ("nu_stiff_adaptive", "hydrostatic_2d.toml", ["domain.l0=0.02", "time.end_time=0.02", "fluid.nu=0.5",
                                                      "time.adaptive=true", "time.dt_min=1e-9"], "adaptive nu")])
    rows = study.run_stability(CASES, tmp_path / "runs", tmp_path / "out", workers=2)
    by = {r["case"]: r for r in rows}
    assert by["rest_short"]["outcome"] == "stable" and by["rest_short"]["lost"] == 0
    assert by["rest_short"]["p_abs_max"] > 0 and abs(by["rest_short"]["volume_error"]) < 0.05
    assert by["nu_stiff"]["outcome"] == "stopped"
    assert "explicit viscosity needs dt <" in by["nu_stiff"]["message"] and "time.adaptive" in by["nu_stiff"]["message"]
    # adaptive: dt follows 0.5 l0^2 / (2 D nu) = 5e-5 s and the run ends
    assert by["nu_stiff_adaptive"]["outcome"] == "stable"
    assert by["nu_stiff_adaptive"]["steps"] == pytest.approx(0.02 / (0.5 * 0.02 ** 2 / (4 * 0.5)), abs=2)
    md = (tmp_path / "out" / "STABILITY.md").read_text()
    assert "| nu_stiff | stiff nu | stopped |" in md and (tmp_path / "out" / "stability.png").is_file()
    assert f"--out {tmp_path / 'out'} --runs {tmp_path / 'runs'}`" in md
    # a rerun reuses the finished cases
    again = study.run_stability(CASES, tmp_path / "runs", tmp_path / "out", workers=1,
                                log=lambda m: None)
    assert [r["outcome"] for r in again] == [r["outcome"] for r in rows]


def test_array_override_sets_an_entry_and_names_a_bad_index():
    from taichi_mps.case import CaseError, load_case
    c = load_case(CASES / "gradual_dam_2d.toml", {"water.0.max": [0.1, 0.3], "dam.height": 0.3})
    assert c.water[0].max == [0.1, 0.3]
    with pytest.raises(CaseError, match=r"water.2.max: expected water.N.KEY with N < 1"):
        load_case(CASES / "gradual_dam_2d.toml", {"water.2.max": [0.1, 0.3]})


def test_every_stability_case_has_a_label_in_words():
    # the figure's rows: no code identifiers (underscores) and no two rows alike
    labels = [study.stability_label(c[0]) for c in study.STABILITY_CASES]
    assert all("_" not in lb for lb in labels), labels
    assert len(set(labels)) == len(labels)

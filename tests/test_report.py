"""The sweep report: its numbers come from the run outputs, and it is remade identically."""
import csv
import json

import numpy as np
import pytest

from taichi_mps.analysis.report import linear_fit, make_report
from taichi_mps.apps.sweep import parse_params, sweep

from helpers import CASES


def test_linear_fit_exact_and_noisy():
    a, b, r2 = linear_fit([0, 0.2, 0.4], [0.3, 0.4, 0.5])
    assert a == pytest.approx(0.5) and b == pytest.approx(0.3) and r2 == pytest.approx(1.0)
    # y = x with one point off by 1: R^2 = 1 - SSres/SStot computed by hand
    x = np.array([0.0, 1, 2, 3])
    y = np.array([0.0, 1, 3, 3])
    a, b, r2 = linear_fit(x, y)
    p = a * x + b
    assert r2 == pytest.approx(1 - ((y - p) ** 2).sum() / ((y - y.mean()) ** 2).sum())
    assert a == pytest.approx(1.1)


@pytest.fixture(scope="module")
def tiny_report(tmp_path_factory):
    runs = tmp_path_factory.mktemp("sweep")
    res = sweep(CASES / "gradual_dam_2d.toml", parse_params(["dam.T=0,0.2"]), runs, workers=2, end_time=0.06,
                fixed=["domain.l0=0.01", "output.frames_every=0.02", "output.image_width=128"],
                log=lambda *a: None)
    assert all(r["status"] == "completed" for r in res)
    out = tmp_path_factory.mktemp("report")
    files = make_report(runs, out)
    return runs, out, files


def test_report_writes_its_figures_and_tables(tiny_report):
    _, out, files = tiny_report
    for f in ("summary.csv", "REPORT.md", "fig3_T0.2.png", "fig4_discharge_T0.2.png", "fig5_instantaneous.png",
              "fig6_stages.png", "fig8a_arrival.png", "fig8b_peak_p1.png", "p1_histories.png",
              "slap_floor_probes.png"):
        assert f in files and (out / f).stat().st_size > 0, f


def test_summary_rows_are_the_run_summaries(tiny_report):
    runs, out, _ = tiny_report
    rows = list(csv.DictReader(open(out / "summary.csv")))
    assert [float(r["T"]) for r in rows] == [0.0, 0.2]
    for r in rows:
        s = json.loads((runs / f"dam.T={r['T'] if r['T'] != '0' else '0'}" / "summary.json").read_text())
        assert float(r["peak_P1_Pa"]) == pytest.approx(s["probes"]["P1"]["peak_filtered"], rel=1e-5)
        assert float(r["wall_time_s"]) == pytest.approx(s["wall_time_s"], rel=1e-5)
        assert int(r["fluid_lost"]) == s["n_fluid"] - s["n_fluid_active_end"] - s["n_escaped"] == 0
        # the discharge mismatch is |integral of the flux - change of V_down| over the water volume
        d = list(csv.DictReader(open(runs / f"dam.T={r['T']}" / "discharge.csv")))
        dv = float(d[-1]["V_down"]) - float(d[0]["V_down"])
        mism = 100 * abs(s["discharge"]["volume_flux_integral"] - dv) / s["discharge"]["volume_total"]
        assert float(r["volume_mismatch_pct"]) == pytest.approx(mism, rel=1e-4, abs=1e-9)
    md = (out / "REPORT.md").read_text()
    assert "| 0 | completed |" in md and "| 0.2 | completed |" in md


def test_report_is_remade_identically(tiny_report, tmp_path):
    runs, out, files = tiny_report
    make_report(runs, tmp_path)
    # the same bits, but for the folder the report names as its own --out
    for f in ("summary.csv", "REPORT.md"):
        assert (tmp_path / f).read_text().replace(str(tmp_path), str(out)) == (out / f).read_text()
    # the REPORT's own command names the sweep it was made from and its withdrawal times
    md = (out / "REPORT.md").read_text()
    assert f"--param dam.T=0,0.2 --out {runs} --workers 2\ntaichi-mps report {runs} --out {out} --force\n" in md


def test_first_impact_is_the_largest_filtered_value_within_the_window_after_arrival():
    from taichi_mps.analysis.measures import first_impact
    t = np.arange(0.0, 1.0, 0.01)
    p = np.where((t > 0.3) & (t < 0.35), 50.0, 0.0) + np.where(t > 0.8, 90.0, 0.0)   # a later, larger peak
    peak, tp = first_impact(t, p, arrival=0.25, window=0.25)
    assert peak == 50.0 and 0.3 < tp < 0.35
    assert np.isnan(first_impact(t, p, arrival=float("nan"))[0])
    assert first_impact(t, p, arrival=0.7, window=0.25)[0] == 90.0


def test_buchner_wall_pressure_data_give_the_published_peaks():
    """The shipped digitisation of Buchner (2002): its first peak is 0.69 rho g H at t sqrt(g/H) = 2.77
    and its later maximum 0.88 at 5.83, the figures quoted for this experiment (first peak about 0.69
    at about 2.75, later maximum about 0.88 at about 5.8), read by the same rule the runs are judged by."""
    from taichi_mps.analysis.measures import load_buchner, wall_pressure_peaks
    d = load_buchner()
    assert d.shape == (98, 2) and np.all(np.diff(d[:, 0]) > 0)
    arrival = d[np.argmax(d[:, 1] >= 0.1), 0]
    first, t_first, later, t_later = wall_pressure_peaks(d[:, 0], d[:, 1], arrival)
    assert (first, t_first) == (0.68698, 2.77411)
    assert (later, t_later) == (0.87672, 5.83288)


def test_report_takes_fig8_from_the_ensemble_means(tiny_report, tmp_path):
    """With --ensemble, Fig. 8a/8b and their claims use the ensemble's means: the REPORT's ensemble table gives
    each T's mean, sd and cv of the members in ensemble.csv (exact), and the Fig. 8a claim quotes the means."""
    runs, _, _ = tiny_report
    ens = tmp_path / "ens"
    ens.mkdir()
    (ens / "ensemble.csv").write_text("T,member,status,arrival_s,first_peak_Pa\n"
                                      "0,0,completed,0.2,1000\n0,1,completed,0.22,1400\n0,2,failed,nan,nan\n"
                                      "0.2,0,completed,0.3,800\n0.2,1,completed,0.32,900\n0.2,2,completed,0.31,850\n")
    out = tmp_path / "rep"
    make_report(runs, out, ensemble=ens)
    md = (out / "REPORT.md").read_text()
    sd0 = np.std([0.2, 0.22], ddof=1)
    assert f"| 0 | 2 | 0.2100 | {sd0:.4f} | {100 * sd0 / 0.21:.2f} % | 1200 | 283 | 23.6 % | 200 |" in md
    assert "| 0.2 | 3 | 0.3100 | 0.0100 | 3.23 % | 850 | 50 | 5.9 % | 29 |" in md
    assert "arrival 0.210 s at T = 0 to 0.310 s at T = 0.2" in md
    # an ensemble of other withdrawal times than the sweep's (here one more): Fig. 8 takes the
    # ensemble's, the floor-probe figure the sweep's
    with open(ens / "ensemble.csv", "a") as f:
        f.write("0.6,0,completed,0.5,700\n0.6,1,completed,0.52,760\n")
    make_report(runs, out, ensemble=ens)
    md = (out / "REPORT.md").read_text()
    assert "| 0.6 | 2 | 0.5100 |" in md
    assert "to 0.510 s at T = 0.6" in md
    # the gradual leader's margin over the runner-up, in standard errors of the difference:
    # 850 - 730 Pa over sqrt(50^2/3 + 42.4^2/2) = 41.6 Pa is 2.9
    assert "120 Pa above T = 0.6 s (730 Pa), 2.9 standard errors of the difference | not reproduced |" in md
    # a leader at T = 0.3 s by 20 Pa over sqrt(14.1^2/2 + 50^2/3) = 30.6 Pa (0.7) is not resolved
    with open(ens / "ensemble.csv", "a") as f:
        f.write("0.3,0,completed,0.4,860\n0.3,1,completed,0.42,880\n")
    make_report(runs, out, ensemble=ens)
    md = (out / "REPORT.md").read_text()
    assert ("20 Pa above T = 0.2 s (850 Pa), 0.7 standard errors of the difference | reproduced by the means, "
            "but not resolved (under 2 standard errors) |") in md
    # a lone member has no spread: its cells show a dash, and a lone leader's margin is not judged
    with open(ens / "ensemble.csv", "a") as f:
        f.write("0.9,0,completed,0.6,990\n")
    make_report(runs, out, ensemble=ens)
    md = (out / "REPORT.md").read_text()
    assert "| 0.9 | 1 | 0.6000 | – | – | 990 | – | – | – |" in md
    assert ("at T = 0.9 s (990 Pa); 120 Pa above T = 0.3 s (870 Pa), the spread unknown (a lone member) | "
            "not reproduced by the means, but not resolved (no spread to judge it by) |") in md


def test_report_refuses_a_non_empty_directory_unless_forced(tiny_report, tmp_path, capsys):
    """A report never overwrites what is already in --out unless --force asks for it: refused with
    exit code 2 before any work, every file byte for byte as it was; with --force it is rewritten."""
    from taichi_mps.apps.cli import main
    runs, _, _ = tiny_report
    out = tmp_path / "out"
    out.mkdir()
    (out / "REPORT.md").write_text("an earlier report")
    (out / "notes.txt").write_text("keep me")
    assert main(["report", str(runs), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(out) in err and "--force" in err
    assert sorted(f.name for f in out.iterdir()) == ["REPORT.md", "notes.txt"]
    assert (out / "REPORT.md").read_text() == "an earlier report"
    assert main(["report", str(runs), "--out", str(out), "--force"]) == 0
    assert (out / "REPORT.md").read_text().startswith("# ") and (out / "summary.csv").is_file()
    assert (out / "notes.txt").read_text() == "keep me"


def test_bench_refuses_to_overwrite_its_json_unless_forced(tmp_path, capsys):
    from taichi_mps.apps.cli import main
    js = tmp_path / "bench.json"
    js.write_text("{}")
    for extra in ([], ["--suite"]):
        args = ["bench"] + ([] if extra else [str(CASES / "hydrostatic_2d.toml")]) + extra + ["--json", str(js)]
        assert main(args) == 2
        err = capsys.readouterr().err
        assert str(js) in err and "--force" in err and js.read_text() == "{}"
    # a path of the wrong kind is refused even with --force: a directory for --json, a file for --out
    assert main(["bench", str(CASES / "hydrostatic_2d.toml"), "--json", str(tmp_path), "--force"]) == 2
    assert "is a directory; expected a file" in capsys.readouterr().err
    assert main(["report", str(tmp_path), "--out", str(js), "--force"]) == 2
    assert "is a file; expected a directory" in capsys.readouterr().err
    assert js.read_text() == "{}"


def test_report_of_a_missing_directory_is_a_clear_error(tmp_path, capsys):
    from taichi_mps.apps.cli import main
    assert main(["report", str(tmp_path / "nothing"), "--out", str(tmp_path / "o")]) == 2
    assert "nothing: no such directory" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "o")]) == 2      # no runs in it
    assert "no run directories" in capsys.readouterr().err

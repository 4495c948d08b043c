"""The ensembles' sampling statistics (analysis/stats.py) against tabulated values and by simulation."""
import math

import numpy as np
import pytest

from taichi_mps.analysis.stats import chi2_cdf, chi2_quantile, cv_interval, sample_stats


# chi-square quantiles as printed in standard tables (e.g. NIST/SEMATECH e-Handbook, table 1.3.6.7.4),
# to the three decimals they give: the tolerance is half a unit of that last digit, relative to the value
TABLE = [(7, 0.05, 2.167), (7, 0.95, 14.067), (15, 0.05, 7.261), (15, 0.95, 24.996), (30, 0.05, 18.493),
         (30, 0.95, 43.773)]


@pytest.mark.parametrize("k, p, x", TABLE)
def test_chi2_quantile_matches_the_table(k, p, x):
    assert chi2_quantile(p, k) == pytest.approx(x, rel=5e-4 / x)


@pytest.mark.parametrize("p", [0.05, 0.5, 0.95])
def test_chi2_quantile_exact_for_one_and_two_degrees_of_freedom(p):
    """k = 1: chi2_p = z_{(1+p)/2}^2 (the square of a standard normal); k = 2: chi2_p = -2 ln(1 - p). The
    bisection stops at 1e-12 relative; the bar is 1e-9."""
    from statistics import NormalDist
    assert chi2_quantile(p, 1) == pytest.approx(NormalDist().inv_cdf(0.5 * (1 + p)) ** 2, rel=1e-9)
    assert chi2_quantile(p, 2) == pytest.approx(-2 * math.log(1 - p), rel=1e-9)


def test_chi2_cdf_exact_cases():
    """k = 2: F(x) = 1 - exp(-x/2) exactly; k = 1: F(x) = erf(sqrt(x/2)). Both to 1e-12 (the series and
    the continued fraction stop at 1e-16 relative)."""
    for x in (0.01, 0.5, 1.0, 3.0, 10.0, 40.0):
        assert chi2_cdf(x, 2) == pytest.approx(1.0 - math.exp(-x / 2), abs=1e-12)
        assert chi2_cdf(x, 1) == pytest.approx(math.erf(math.sqrt(x / 2)), abs=1e-12)
    assert chi2_quantile(0.5, 2) == pytest.approx(2 * math.log(2), rel=1e-10)


def test_cv_interval_covers_the_true_cv_at_its_level():
    """20 000 ensembles of 8 normal members with cv 0.1: the 90 % interval holds the true cv in 90 % of
    them. The binomial sd of the share is 0.21 %; the bar, 1 %, is 4.7 of those and still tells an
    interval of 88 or 92 % from one of 90 %. The interval leaves out the mean's own error (about 3.5 %
    of the mean here); the coverage stays within the bar with it."""
    rng = np.random.default_rng(7)
    trials = 20000
    v = rng.normal(1000.0, 100.0, (trials, 8))
    hits = 0
    for row in v:
        lo, hi = cv_interval(float(row.std(ddof=1)), float(row.mean()), 8, 0.9)
        hits += lo <= 0.1 <= hi
    assert abs(hits / trials - 0.9) < 0.01


def test_cv_interval_edges():
    for args in ((1.0, 10.0, 1), (1.0, 10.0, 0), (math.nan, 10.0, 5), (1.0, 0.0, 5), (1.0, math.nan, 5)):
        assert all(math.isnan(v) for v in cv_interval(*args))
    lo, hi = cv_interval(8.5, 100.0, 8, 0.9)
    # (n - 1) / chi2 quantiles of 7 degrees of freedom from the table above
    assert lo == pytest.approx(0.085 * math.sqrt(7 / 14.067), rel=1e-4)
    assert hi == pytest.approx(0.085 * math.sqrt(7 / 2.167), rel=1e-4)
    with pytest.raises(ValueError):
        chi2_quantile(1.0, 3)


def test_ensemble_md_gives_each_mean_its_standard_error_and_each_cv_its_interval(tmp_path):
    """Three members at T = 0.2 with arrivals 0.30, 0.31, 0.32 s and peaks 900, 1000, 1100 Pa: sd 0.01 s
    and 100 Pa exactly, se sd / sqrt(3), and the cv's interval from the chi-square quantiles of 2 degrees
    of freedom, which are exact: chi2_p(2) = -2 ln(1 - p)."""
    from taichi_mps.apps.ensemble import summarise, write_ensemble
    rows = [dict(T="0.2", member=k, status="completed", arrival_s=a, first_peak_Pa=p)
            for k, (a, p) in enumerate([(0.30, 900.0), (0.31, 1000.0), (0.32, 1100.0)])]
    rows.append(dict(T="0.2", member=3, status="failed", arrival_s=math.nan, first_peak_Pa=math.nan))
    s, = summarise(rows)
    assert s["members"] == 3
    assert s["arrival_sd"] == pytest.approx(0.01, rel=1e-9) and s["peak_sd"] == pytest.approx(100.0, rel=1e-12)
    assert s["peak_se"] == pytest.approx(100.0 / math.sqrt(3), rel=1e-12)
    q_hi, q_lo = -2 * math.log(0.05), -2 * math.log(0.95)
    assert s["peak_cv_lo"] == pytest.approx(0.1 * math.sqrt(2 / q_hi), rel=1e-9)
    assert s["peak_cv_hi"] == pytest.approx(0.1 * math.sqrt(2 / q_lo), rel=1e-9)
    write_ensemble(rows, tmp_path)
    line = next(ln for ln in (tmp_path / "ENSEMBLE.md").read_text().splitlines() if ln.startswith("| 0.2 |"))
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[:3] == ["0.2", "3", "0.3100 ± 0.0058"]
    assert cells[6] == "1000 ± 58" and cells[7] == "100" and cells[8] == "10.0 %"
    # 0.1 sqrt(2 / 5.9915) = 0.0578 and 0.1 sqrt(2 / 0.10259) = 0.4415
    assert cells[9] == "5.8 … 44.2 %"
    # one member: a mean, but no spread (no false zeros)
    one = [dict(T="0", member=0, status="completed", arrival_s=0.2, first_peak_Pa=1000.0)]
    write_ensemble(one, tmp_path)
    line = next(ln for ln in (tmp_path / "ENSEMBLE.md").read_text().splitlines() if ln.startswith("| 0 |"))
    assert [c.strip() for c in line.strip("|").split("|")] == ["0", "1", "0.2000 ± –", "–", "–", "–",
                                                              "1000 ± –", "–", "–", "–"]


def test_ensemble_tabulate_runs_nothing_and_lists_every_member_with_its_status(tmp_path, capsys, monkeypatch):
    """--tabulate writes ensemble.csv and ENSEMBLE.md from the member directories already there: a
    completed member counts, a stopped one is listed with its status and left out of the means. Bad
    input (no directory, a directory without members, no --members without --tabulate) stops with
    exit code 2 and a message naming what was wrong."""
    import csv
    import json
    from pathlib import Path
    from taichi_mps.apps.cli import main
    case = str(Path(__file__).resolve().parents[1] / "cases" / "gradual_dam_2d.toml")
    out = tmp_path / "ens"
    for seed, status, arr, peak in ((0, "completed", 0.31, 900.0), (1, "completed", 0.33, 1100.0),
                                    (2, "interrupted", 0.30, 500.0)):
        d = out / f"dam.T=0.2,water.seed={seed}"
        d.mkdir(parents=True)
        (d / "summary.json").write_text(json.dumps(dict(status=status, probes=dict(
            P1=dict(arrival_time=arr, first_peak_filtered=peak)))))
    import taichi_mps.apps.ensemble as ens

    def no_run(*a, **k):
        raise AssertionError("--tabulate must not run members")
    monkeypatch.setattr(ens, "sweep", no_run)
    assert main(["ensemble", case, "--out", str(out), "--tabulate"]) == 0
    rows = list(csv.DictReader(open(out / "ensemble.csv")))
    assert [(r["member"], r["status"]) for r in rows] == [("0", "completed"), ("1", "completed"), ("2", "interrupted")]
    line = next(ln for ln in (out / "ENSEMBLE.md").read_text().splitlines() if ln.startswith("| 0.2 |"))
    assert "| 0.2 | 2 | 0.3200 ± 0.0100 |" in line and "1000 ± 100" in line
    capsys.readouterr()
    assert main(["ensemble", case, "--out", str(out), "--tabulate", "--members", "4"]) == 2
    assert "--tabulate runs nothing" in capsys.readouterr().err
    assert main(["ensemble", case, "--out", str(tmp_path / "none"), "--tabulate"]) == 2
    assert "no such ensemble directory" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["ensemble", case, "--out", str(tmp_path / "empty"), "--tabulate"]) == 2
    assert "holds no member runs" in capsys.readouterr().err
    assert main(["ensemble", case, "--out", str(tmp_path / "x")]) == 2
    assert "--members N is needed" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_sample_stats_exact_values_and_what_a_lone_member_gives():
    """Mean, sample sd (n - 1), cv and count over the finite values only: [1, 2, 3] gives 2, 1, 0.5, 3
    exactly; NaN and inf are left out; one value has no spread (NaN, not 0); none gives n = 0."""
    m, sd, cv, n = sample_stats([1.0, math.nan, 2.0, math.inf, 3.0])
    assert (m, sd, cv, n) == (2.0, 1.0, 0.5, 3)
    m, sd, cv, n = sample_stats(np.array([-4.0, -2.0]))
    assert (m, sd, n) == (-3.0, math.sqrt(2.0), 2) and cv == pytest.approx(math.sqrt(2.0) / 3.0, rel=1e-15)
    m, sd, cv, n = sample_stats([5.0])
    assert m == 5.0 and n == 1 and math.isnan(sd) and math.isnan(cv)
    assert sample_stats([math.nan])[3] == 0 and math.isnan(sample_stats([])[0])

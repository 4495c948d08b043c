"""The 3D sweep report: numbers from the run outputs, figures drawn, remade identically."""
import csv
import json

import numpy as np
import pytest

from taichi_mps.analysis.report3d import FIG10_TIMES, _panel_figure, make_report_3d, p1_peaks
from taichi_mps.apps.sweep import parse_params, sweep

from helpers import CASES


def test_p1_peaks_finds_separated_maxima_after_arrival():
    t = np.arange(0, 1.0, 0.001)
    p = 1000 * np.exp(-((t - 0.40) / 0.01) ** 2) + 600 * np.exp(-((t - 0.47) / 0.01) ** 2) \
        + 100 * np.exp(-((t - 0.52) / 0.01) ** 2) + 2000 * np.exp(-((t - 0.2) / 0.01) ** 2)
    pk = p1_peaks(t, p, arrival=0.35)
    # the one before arrival and the one under half the window's largest are not counted
    assert [round(a, 3) for a, _ in pk] == [0.4, 0.47]
    assert pk[0][1] == pytest.approx(1000, rel=1e-3) and pk[1][1] == pytest.approx(600, rel=1e-3)
    assert p1_peaks(t, p, arrival=float("nan")) == []


@pytest.fixture(scope="module")
def tiny_report_3d(tmp_path_factory):
    runs = tmp_path_factory.mktemp("sweep3d")
    res = sweep(CASES / "gradual_dam_3d.toml", parse_params(["dam.T=0.1,0.2"]), runs, workers=2, end_time=0.02,
                fixed=["domain.l0=0.02", "output.frames_every=0.01", "output.image_width=96"], log=lambda *a: None)
    assert all(r["status"] == "completed" for r in res)
    two = tmp_path_factory.mktemp("two") / "summary.csv"
    two.write_text("T,arrival_P1_s,impact_P1_Pa,impact_P1_time_s\n0.2,0.25,1000,0.3\n")
    out = tmp_path_factory.mktemp("report3d")
    return runs, out, two, make_report_3d(runs, out, two)


def test_report_3d_writes_its_figures_and_tables(tiny_report_3d):
    _, out, _, files = tiny_report_3d
    for f in ("summary.csv", "fig10_flow.png", "fig10_side.png", "fig11_p1.png", "comparison_2d_3d.csv",
              "REPORT.md"):
        assert f in files and (out / f).stat().st_size > 0, f
    from PIL import Image
    img = np.asarray(Image.open(out / "fig10_flow.png"))
    # water is drawn (coloured pixels, not only white and grey)
    assert (np.ptp(img.reshape(-1, 3).astype(int), axis=1) > 60).any()


def test_side_view_panels_have_axes_in_metres_framing_the_tank(tiny_report_3d, tmp_path):
    from taichi_mps.analysis.report import load_sweep
    from taichi_mps.render.frames3d import tank_renderer
    runs = load_sweep(tiny_report_3d[0])
    c = runs[0].case
    side = tank_renderer(c, 200000, view="side", vmin=0.0, vmax=2.0, label="m/s", width_px=96)
    lims = _panel_figure(tmp_path / "side.png", side, runs, FIG10_TIMES[:2], lambda s: s["p"], "Pa", True)
    assert len(lims) == 2 and all(len(row) == 2 for row in lims)       # a row per run, a column per time
    (x0, x1), (y0, y1) = lims[0][0]
    lo, hi = c.tank_box()
    # the framed box is the tank plus its wall layers and one l0: the tank inside, within a wall's
    # thickness plus 2 l0 on each side (pixel rounding of the picture's height: one pixel)
    pad = c.wall_thickness + 2 * c.domain.l0
    assert x0 < lo[0] and x1 > hi[0] and x0 > lo[0] - pad and x1 < hi[0] + pad
    assert y0 < lo[1] and y1 > hi[1] and y0 > lo[1] - pad - 1 / side.px_per_unit and y1 < hi[1] + pad


def test_report_3d_rows_are_the_run_summaries(tiny_report_3d):
    runs, out, _, _ = tiny_report_3d
    rows = list(csv.DictReader(open(out / "summary.csv")))
    assert [float(r["T"]) for r in rows] == [0.1, 0.2]
    for r in rows:
        s = json.loads((runs / f"dam.T={r['T']}" / "summary.json").read_text())
        assert float(r["wall_time_s"]) == pytest.approx(s["wall_time_s"], rel=1e-5)
        assert int(r["fluid_lost"]) == s["n_fluid"] - s["n_fluid_active_end"] - s["n_escaped"] == 0
        assert (out / f"probes_T{r['T']}.csv").read_bytes() == (runs / f"dam.T={r['T']}" / "probes.csv").read_bytes()
    comp = list(csv.DictReader(open(out / "comparison_2d_3d.csv")))
    assert [float(c["T"]) for c in comp] == [0.2]          # only the T the 2D table has
    assert float(comp[0]["arrival_2d_s"]) == 0.25


def test_report_3d_is_remade_identically(tiny_report_3d, tmp_path):
    runs, out, two, files = tiny_report_3d
    make_report_3d(runs, tmp_path, two)
    for f in ("summary.csv", "REPORT.md", "comparison_2d_3d.csv"):
        assert (tmp_path / f).read_text() == (out / f).read_text()
    for f in ("fig10_flow.png", "fig10_side.png"):
        assert (tmp_path / f).read_bytes() == (out / f).read_bytes()

"""The scale matrix: its case files and its measures (against hand-made run directories)."""
import json
import math
import tomllib

import numpy as np
import pytest

from taichi_mps.case import case_from_dict
from taichi_mps.apps.scales import BARS, case_text, config_name, configurations, measure


def test_every_configuration_is_a_valid_case_on_whole_l0():
    cfgs = configurations()
    assert len(cfgs) == 2 * 9 + 2
    for H, aspect, res in cfgs:
        case = case_from_dict(tomllib.loads(case_text(H, aspect, res)))
        l0 = case.domain.l0
        assert l0 == pytest.approx(H / res)
        for length in (case.domain.tank_length, case.water[0].max[0], case.water[0].max[1]):
            assert abs(length / l0 - round(length / l0)) < 1e-9
        assert case.domain.tank_length == pytest.approx((aspect + 3) * H)
        assert case.time.end_time * math.sqrt(9.81 / H) == pytest.approx(8.0)
        assert case.probes[0].position == pytest.approx([case.domain.tank_length, 0.1 * H])
        assert case.dam is None and case.time.adaptive


def _snap(path, t, x, p):
    n = len(x)
    np.savez(path, t=t, x=np.array(x, float), v=np.zeros((n, 2)), p=np.array(p, float),
             kind=np.zeros(n, np.int32), active=np.ones(n, bool), is_dam=np.zeros(n, bool))


def test_measure_reads_the_fluid_range_before_the_front_arrives_and_the_late_probe(tmp_path):
    H, aspect, res = 0.1, 0.5, 50
    l0, rgh, length = H / res, 1000 * 9.81 * H, (0.5 + 3) * H
    d = tmp_path / config_name(H, aspect, res)
    (d / "snapshots").mkdir(parents=True)
    (d / "summary.json").write_text(json.dumps(dict(status="completed", t_end=0.81, n_fluid=4, wall_time_s=1.0)))
    # four particles near the floor (each has the others as neighbours): the front is their largest x
    def block(x0):
        return [[x0, 0.5 * l0], [x0 - l0, 0.5 * l0], [x0, 1.5 * l0], [x0 - l0, 1.5 * l0]]
    _snap(d / "snapshots" / "000000.npz", 0.0, block(0.05), [0.0, 0.2 * rgh, 0.9 * rgh, 0.1 * rgh])
    _snap(d / "snapshots" / "000001.npz", 0.1, block(0.2), [-0.3 * rgh, 1.2 * rgh, 0.0, 0.0])
    _snap(d / "snapshots" / "000002.npz", 0.2, block(length - 0.5 * l0), [-9 * rgh, 9 * rgh, 0.0, 0.0])
    tau = math.sqrt(9.81 / H)
    t = np.arange(0.0, 0.81, 1e-4)
    # +-0.1 about 0.5 from t sqrt(g/H) = 4 on; before, 0.5 with a spike of 7 at t sqrt(g/H) = 2 (left out)
    raw = np.where(t * tau >= 4, 0.5 + 0.1 * np.where(np.arange(len(t)) % 2 == 0, 1.0, -1.0), 0.5)
    raw[np.argmin(np.abs(t * tau - 2.0))] = 7.0
    raw *= rgh
    lines = ["t,far_raw,far_filtered"] + [f"{a:.10g},{b:.10g},{b:.10g}" for a, b in zip(t, raw)]
    (d / "probes.csv").write_text("\n".join(lines) + "\n")
    m = measure(d, H, aspect, res)
    assert m["p_min"] == pytest.approx(-0.3) and m["p_max"] == pytest.approx(1.2)   # the third is past the wall
    assert m["p_999"] == pytest.approx(np.percentile([-0.3, 1.2, 0.0, 0.0], 99.9))   # 1.1964, from the second
    assert m["t_reach_star"] == pytest.approx(0.2 * tau)
    assert m["probe_min"] == pytest.approx(0.4) and m["probe_max"] == pytest.approx(0.6)
    assert m["probe_rms"] == pytest.approx(0.1, rel=0.02)     # +-0.1 step to step about a mean of 0.5
    assert m["passes"] == (m["probe_rms"] <= BARS["probe_rms"])


def test_the_front_has_reached_a_wall_when_water_touches_it_at_any_height():
    """measures.touches_wall: a 2 x 2 clump (each particle has 3 neighbours within 2.1 l0) whose nearest
    particle is 1.5 l0 from the wall x = 1 counts, at 0.5 m above the floor too; the same clump 2.5 l0 away
    and a lone drop 0.5 l0 from the wall do not."""
    from taichi_mps.analysis.measures import touches_wall
    l0 = 0.01
    def snap(pts):
        pts = np.array(pts, float)
        return dict(x=pts, kind=np.zeros(len(pts), int), active=np.ones(len(pts), bool))
    def clump(x0, y0):
        return [[x0, y0], [x0 - l0, y0], [x0, y0 + l0], [x0 - l0, y0 + l0]]
    assert touches_wall(snap(clump(1 - 1.5 * l0, 0.5)), l0, 2.1 * l0, 1.0)
    assert not touches_wall(snap(clump(1 - 2.5 * l0, 0.5)), l0, 2.1 * l0, 1.0)
    assert not touches_wall(snap(clump(0.5, 0.0) + [[1 - 0.5 * l0, 0.3]]), l0, 2.1 * l0, 1.0)


def _resolved(H, aspect, res, sets=()):
    from taichi_mps.case import case_to_toml, parse_overrides
    return case_to_toml(case_from_dict(_apply(tomllib.loads(case_text(H, aspect, res)), parse_overrides(list(sets)))))


def _apply(data, overrides):
    from taichi_mps.case import apply_override
    for k, v in overrides.items():
        apply_override(data, k, v)
    return data


def test_a_kept_row_returns_only_for_its_own_resolved_case(tmp_path):
    # the key is the case as it resolves, every default written out: the same case text under other
    # overrides, or under other defaults of the model, is another case
    from taichi_mps.apps.scales import load_row, save_row
    H, aspect, res = 0.1, 0.5, 50
    key = _resolved(H, aspect, res, ["model.gamma=0.002"])
    row = dict(name=config_name(H, aspect, res), H=H, p_max=1.43, probe_rms=math.nan, passes=True)
    save_row(tmp_path, row, key, ["model.gamma=0.002"])
    json.loads((tmp_path / "rows" / f"{row['name']}.json").read_text())      # strict JSON (no NaN)
    back = load_row(tmp_path, row["name"], key)
    assert back["p_max"] == 1.43 and back["passes"] is True and math.isnan(back["probe_rms"])
    assert load_row(tmp_path, row["name"], _resolved(H, aspect, res)) is None                # other overrides
    assert load_row(tmp_path, row["name"], _resolved(H, aspect, 100, ["model.gamma=0.002"])) is None
    other_default = key.replace("entry_relaxation = 0.1", "entry_relaxation = 1.0")
    assert other_default != key and load_row(tmp_path, row["name"], other_default) is None
    assert load_row(tmp_path, "H9_LH9_res9", key) is None                                     # never measured
    # a row kept before an option existed (no line for it) is the same case when the option is at its
    # default, and another case when it is not
    older = "\n".join(line for line in key.splitlines() if not line.startswith("wall_pressure "))
    assert older != key
    save_row(tmp_path, row, older, ["model.gamma=0.002"])
    assert load_row(tmp_path, row["name"], key)["p_max"] == 1.43
    assert load_row(tmp_path, row["name"], key.replace('wall_pressure = "divergence"', 'wall_pressure = "neumann"')) is None
    # model.re_grad = 0 stands for the 2D radius 2.3: a row kept with 2.3 spelled out is the same case
    assert "re_grad = 0.0" in key
    save_row(tmp_path, row, key.replace("re_grad = 0.0", "re_grad = 2.3"), ["model.gamma=0.002"])
    assert load_row(tmp_path, row["name"], key)["p_max"] == 1.43
    assert load_row(tmp_path, row["name"], key.replace("re_grad = 0.0", "re_grad = 2.48")) is None
    save_row(tmp_path, row, key, ["model.gamma=0.002"])                   # kept with 0, asked for with 2.3
    assert load_row(tmp_path, row["name"], key.replace("re_grad = 0.0", "re_grad = 2.3"))["p_max"] == 1.43


def test_the_study_does_not_rerun_a_configuration_whose_row_is_kept(tmp_path, monkeypatch):
    import taichi_mps.apps.scales as sc
    from taichi_mps.apps.scales import run_scales, save_row

    def refuse(*a, **k):
        raise AssertionError("no run expected")
    monkeypatch.setattr(sc, "each_completed", lambda fn, todo, workers: refuse() if todo else iter(()))
    monkeypatch.setattr(sc, "_plot", lambda rows, path: None)
    H, aspect, res = 0.1, 0.5, 50
    name = config_name(H, aspect, res)
    row = dict(name=name, H=H, LH=aspect, H_l0=res, l0=H / res, n_fluid=1250, status="completed",
               t_end_star=8.0, t_reach_star=2.5, p_min=0.0, p_max=1.43, p_999=1.14, probe_min=0.06,
               probe_max=1.47, probe_rms=0.065, passes=True, wall_s=27.0, message="")
    save_row(tmp_path / "out", row, _resolved(H, aspect, res), [])
    rows = run_scales(tmp_path / "runs", tmp_path / "out", only=[name], log=lambda m: None)
    assert [r["name"] for r in rows] == [name] and rows[0]["p_max"] == 1.43
    md = (tmp_path / "out" / "SCALES.md").read_text()
    assert "| 0.1 | 0.5 | 50 | 1250 | completed |" in md
    # the table names every configuration not yet measured at these settings
    others = [config_name(*c) for c in configurations() if config_name(*c) != name]
    assert "Not yet run at these settings: " + ", ".join(others) + "." in md
    # a row kept from a run of another configuration enters the table too, though --only names one
    other = config_name(0.3, 2.0, 50)
    save_row(tmp_path / "out", dict(row, name=other, H=0.3, LH=2.0), _resolved(0.3, 2.0, 50), [])
    rows = run_scales(tmp_path / "runs", tmp_path / "out", only=[name], log=lambda m: None)
    assert [r["name"] for r in rows] == [name, other]
    assert other not in (tmp_path / "out" / "SCALES.md").read_text().split("Not yet run")[1]
    # with other overrides the kept row does not count: the run is due
    with pytest.raises(AssertionError, match="no run expected"):
        run_scales(tmp_path / "runs", tmp_path / "out", only=[name], sets=["model.gamma=0.002"], log=lambda m: None)

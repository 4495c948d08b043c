"""Case files: every shipped case loads; every validation rule gives a clear error (exit 2)."""
import subprocess
import sys

import numpy as np
import pytest

from taichi_mps.case import CaseError, case_from_dict, case_to_toml, load_case
from taichi_mps.apps.cli import main

from helpers import CASES, ROOT

BASE = (CASES / "gradual_dam_2d.toml").read_text()


@pytest.mark.parametrize("path", sorted(CASES.glob("*.toml")), ids=lambda p: p.name)
def test_shipped_cases_load_and_round_trip(path, tmp_path):
    case = load_case(path)
    f = tmp_path / "c.toml"
    f.write_text(case_to_toml(case))
    assert load_case(f) == case


def write(tmp_path, text):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    return f


BAD = [
    # (description, edit of the base file, words the message must contain)
    ("unknown key", lambda s: s.replace("[dam]", "[dam]\nwidth = 3"), ["dam.width", "unknown key"]),
    ("unknown table", lambda s: s + "\n[solverr]\ncg_tol = 1e-8\n", ["solverr", "unknown key"]),
    ("wrong type", lambda s: s.replace("l0 = 0.002", 'l0 = "fine"'), ["domain.l0", "'fine'", "expected a number"]),
    ("l0 <= 0", lambda s: s.replace("l0 = 0.002", "l0 = 0.0"), ["domain.l0", "0.0", "expected > 0"]),
    ("dt <= 0", lambda s: s.replace("dt = 1e-4", "dt = -1e-4"), ["time.dt", "-0.0001", "expected > 0"]),
    ("T < 0", lambda s: s.replace("T = 0.2", "T = -0.1"), ["dam.T", "-0.1", "expected >= 0"]),
    ("gamma > 1", lambda s: s.replace("[time]", "[model]\ngamma = 1.5\n\n[time]"), ["model.gamma", "1.5", "expected <= 1"]),
    ("gamma < 0", lambda s: s.replace("[time]", "[model]\ngamma = -0.5\n\n[time]"), ["model.gamma", "-0.5", "expected >= 0"]),
    ("bool type", lambda s: s.replace("[time]", "[model]\ncollision = 1\n\n[time]"), ["model.collision", "true or false"]),
    ("bad choice", lambda s: s.replace("[time]", "[model]\ngradient = \"diff\"\n\n[time]"), ["model.gradient", "'diff'", "one of"]),
    ("water outside tank", lambda s: s.replace("max = [0.1, 0.2]", "max = [0.1, 0.5]"), ["water[0]", "inside the tank"]),
    ("overlapping blocks", lambda s: s + "\n[[water]]\nmin = [0.05, 0.1]\nmax = [0.09, 0.15]\n", ["water[0] and water[1]", "overlap"]),
    ("water overlaps dam", lambda s: s.replace("max = [0.1, 0.2]", "max = [0.104, 0.2]"), ["water[0] and dam", "overlap"]),
    ("probe outside", lambda s: s.replace("position = [0.4, 0.05]", "position = [0.5, 0.05]"), ["probes[0].position", "inside the tank"]),
    ("probe wrong length", lambda s: s.replace("position = [0.4, 0.05]", "position = [0.4]"), ["probes[0].position", "expected 2 numbers"]),
    ("probe missing name", lambda s: s.replace('name = "P1"\n', ""), ["probes[0].name", "missing"]),
    ("not toml", lambda s: s + "\n[[[", ["not valid TOML"]),
    ("precision", lambda s: s.replace("[time]", "[solver]\nprecision = \"f16\"\n\n[time]"), ["solver.precision", "'f16'"]),
    ("entry relaxation 0", lambda s: s.replace("[time]", "[model]\nentry_relaxation = 0.0\n\n[time]"),
     ["model.entry_relaxation", "0.0", "expected > 0"]),
    ("gradient_self without sum", lambda s: s.replace("[time]", "[model]\ngradient = \"min\"\ngradient_self = 0.25\n\n[time]"),
     ["model.gradient_self", "0.25", "'min'"]),
    ("gradient_self out of range", lambda s: s.replace("[time]", "[model]\ngradient_self = 2.0\n\n[time]"),
     ["model.gradient_self", "2.0", "expected <= 1"]),
    ("re_grad below one spacing", lambda s: s.replace("[time]", "[model]\nre_grad = 0.5\n\n[time]"),
     ["model.re_grad", "0.5", "1 <= re_grad"]),
]


@pytest.mark.parametrize("desc,edit,words", BAD, ids=[b[0] for b in BAD])
def test_bad_input_message_and_exit_code(desc, edit, words, tmp_path, capsys):
    f = write(tmp_path, edit(BASE))
    with pytest.raises(CaseError):
        load_case(f)
    out = tmp_path / "out"
    code = main(["run", str(f), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    for w in words:
        assert w in err, (w, err)
    assert "Traceback" not in err
    assert not out.exists()          # nothing done before the error


def test_bad_input_from_the_command_line_is_exit_2_without_traceback(tmp_path):
    f = write(tmp_path, BASE.replace("l0 = 0.002", "l0 = -1"))
    r = subprocess.run([sys.executable, "-m", "taichi_mps", "run", str(f), "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2
    assert "domain.l0 = -1.0" in r.stderr and "expected > 0" in r.stderr
    assert "Traceback" not in r.stderr


def test_bad_override_is_reported(tmp_path, capsys):
    code = main(["run", str(CASES / "gradual_dam_2d.toml"), "--out", str(tmp_path / "o"), "--set", "dam.T=-1"])
    assert code == 2 and "dam.T = -1.0" in capsys.readouterr().err


def test_f32_with_too_small_tolerance_is_refused():
    from taichi_mps.core.solver import MPSSolver
    case = load_case(CASES / "hydrostatic_2d.toml", {"solver.precision": "f32", "domain.l0": 0.02})
    with pytest.raises(CaseError, match="solver.cg_tol"):
        MPSSolver(case)


def test_readme_case_reference_lists_every_option_with_its_default():
    from taichi_mps.case import reference_rows
    from helpers import ROOT
    readme = (ROOT / "docs" / "cases.md").read_text()
    for key, typ, default, doc in reference_rows():
        name = typ if isinstance(typ, str) else typ.__name__
        assert f"| `{key}` | {name} | `{default}` | {doc} |" in readme, key


def test_water_jitter_moves_the_fluid_by_at_most_its_size_and_repeats_with_its_seed():
    """water.jitter = j: each initial fluid coordinate moves by a uniform offset in [-j, j] l0, drawn from
    the block's seed; 0 (the default) is the exact lattice. 'water.jitter' sets every block."""
    from taichi_mps.core.geometry import water_particles
    base = load_case(CASES / "dam_break_2d.toml")
    x0 = water_particles(base)
    j = 1e-3
    a = water_particles(load_case(CASES / "dam_break_2d.toml", {"water.jitter": j, "water.seed": 3}))
    b = water_particles(load_case(CASES / "dam_break_2d.toml", {"water.jitter": j, "water.seed": 3}))
    c = water_particles(load_case(CASES / "dam_break_2d.toml", {"water.jitter": j, "water.seed": 4}))
    l0 = base.domain.l0
    off = np.abs(a - x0)
    assert off.max() <= j * l0 and off.max() > 0.9 * j * l0      # uniform: the largest of 10 000 is near j
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0
    np.testing.assert_array_equal(water_particles(load_case(CASES / "dam_break_2d.toml", {"water.jitter": 0.0})), x0)
    with pytest.raises(CaseError, match=r"water\[0\]\.jitter = 0\.5: out of range, expected <= 0\.1"):
        load_case(CASES / "dam_break_2d.toml", {"water.jitter": 0.5})


def test_a_tank_extent_that_is_not_a_whole_number_of_l0_is_refused():
    """1.61 m at l0 = 0.004 would put the far wall at 1.612 m: refused, naming the key, the value, where the
    wall would stand and the nearest whole multiples (the width likewise in 3D)."""
    d = {"domain": {"dim": 2, "l0": 0.004, "tank_length": 1.61}, "water": [{"min": [0, 0], "max": [0.6, 0.3]}]}
    with pytest.raises(CaseError, match=r"domain.tank_length = 1.61: expected a whole number of l0 = 0.004 "
                                        r"\(the wall would stand at 1.612 m\); for example 1.608 or 1.612"):
        case_from_dict(d)
    d["domain"]["tank_length"] = 1.612
    case_from_dict(d)
    d3 = {"domain": {"dim": 3, "l0": 0.01, "tank_length": 0.4, "tank_width": 0.105},
          "water": [{"min": [0, 0, 0], "max": [0.1, 0.1, 0.1]}]}
    with pytest.raises(CaseError, match=r"domain.tank_width = 0.105"):
        case_from_dict(d3)


def test_a_resolved_case_spells_out_the_gradient_radius_of_its_dimension():
    """Case.resolved: model.re_grad = 0 becomes the dimension's radius (2.3 in 2D, 2.48 in 3D), so a case
    with that radius written out compares equal to the one with 0, and one with the other dimension's
    radius does not; an explicit radius is kept."""
    from taichi_mps.case import RE_GRAD_STABLE
    for name, dim in (("dam_break_2d", 2), ("dam_break_3d", 3)):
        zero = load_case(CASES / f"{name}.toml")
        assert zero.domain.dim == dim and zero.model.re_grad == 0
        spelled = load_case(CASES / f"{name}.toml", {"model.re_grad": RE_GRAD_STABLE[dim]})
        other = load_case(CASES / f"{name}.toml", {"model.re_grad": RE_GRAD_STABLE[5 - dim]})
        assert zero != spelled and zero.resolved() == spelled.resolved() == spelled
        assert zero.resolved().model.re_grad == RE_GRAD_STABLE[dim]
        assert other.resolved() != zero.resolved() and other.resolved() == other

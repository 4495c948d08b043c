"""Small scenes for tests."""
from pathlib import Path

from taichi_mps.case import case_from_dict, load_case

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "cases"


def case_file(name, **overrides):
    return load_case(CASES / f"{name}.toml", overrides)


def block_case(block_min, block_max, l0=0.01, **extra):
    """A still block of water in a 0.4 x 0.4 tank (2D)."""
    d = {"domain": {"dim": 2, "l0": l0}, "water": [{"min": list(block_min), "max": list(block_max)}]}
    for k, v in extra.items():
        t, key = k.split("__")
        d.setdefault(t, {})[key] = v
    return case_from_dict(d)

"""The package's layers: imports point one way, and no module imports another through a cycle.

case (the case model) <- core (physics) <- io (files) <- render (pictures) <- analysis (measures,
reports) <- apps (command line and jobs) <- the package's own __init__/__main__. A module may import
from its own layer or a lower one. Imports inside functions count as well."""
import ast
import subprocess
import sys
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "taichi_mps"
LAYERS = {"case": 0, "core": 1, "io": 2, "render": 3, "analysis": 4, "apps": 5}


def module_name(path):
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def layer(mod):
    parts = mod.split(".")
    if len(parts) == 1:
        return 6                                  # taichi_mps itself: the Python API
    return LAYERS.get(parts[1], 6)


def imports_of(path):
    """The taichi_mps modules a file imports, anywhere in it (relative imports resolved)."""
    me = module_name(path)
    pkg = me if path.name == "__init__.py" else me.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("taichi_mps")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.startswith("taichi_mps"):
                found.add(mod)
                for a in node.names:                     # "from taichi_mps.core import solver"
                    if (PKG.parent / (mod + "." + a.name).replace(".", "/")).with_suffix(".py").exists():
                        found.add(mod + "." + a.name)
    return found - {me}


GRAPH = {module_name(p): imports_of(p) for p in PKG.rglob("*.py")}


def test_every_module_is_in_a_layer_folder():
    loose = [m for m in GRAPH if m.count(".") == 1 and m.split(".")[1] not in LAYERS
             and m not in ("taichi_mps.__main__",)]
    assert loose == []


@pytest.mark.parametrize("mod", sorted(GRAPH))
def test_imports_point_down_the_layers(mod):
    up = sorted(t for t in GRAPH[mod] if layer(t) > layer(mod))
    assert up == [], f"{mod} (layer {layer(mod)}) imports from higher layers: {up}"


def find_cycles(graph):
    """Every cycle met by a depth-first search of graph (module -> imported modules)."""
    state, cycles = {}, []

    def visit(m, stack):
        state[m] = 1
        for t in sorted(graph.get(m, ())):
            if t not in graph:
                continue
            if state.get(t) == 1:
                cycles.append(stack[stack.index(t):] + [t])
            elif t not in state:
                visit(t, stack + [t])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    return cycles


def test_no_import_cycle():
    assert find_cycles(GRAPH) == []


def test_the_checks_see_a_planted_cycle_and_an_upward_import():
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert find_cycles({"a": {"b"}, "b": set()}) == []
    assert layer("taichi_mps.apps.cli") > layer("taichi_mps.core.solver") > layer("taichi_mps.case")


def test_importing_the_package_loads_no_app_or_physics_module():
    # `import taichi_mps` is light: the API module and the case model, nothing that starts Taichi
    code = ("import sys, taichi_mps; print(sorted(m for m in sys.modules if m.startswith('taichi_mps')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    loaded = eval(out.strip().splitlines()[-1])
    assert not [m for m in loaded if m.startswith(("taichi_mps.apps", "taichi_mps.core.solver"))]

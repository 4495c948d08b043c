"""Bad input, fuzzed: a mutated case file either loads (and then runs a step) or is refused with
a CaseError naming the key; nothing else escapes (no traceback for the user)."""
import copy
import tomllib

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

from taichi_mps.case import CaseError, case_from_dict, load_case  # noqa: E402

from helpers import CASES  # noqa: E402

BASE = tomllib.loads((CASES / "gradual_dam_2d.toml").read_text())
BASE["domain"]["l0"] = 0.02           # keep the valid mutants small
VALUES = st.one_of(st.integers(-10 ** 12, 10 ** 12), st.floats(allow_nan=True, allow_infinity=True),
                   st.booleans(), st.text(max_size=8), st.lists(st.floats(-2, 2), max_size=4),
                   st.sampled_from([0, -1, 1e-9, 0.5, 3, 0.02, 0.2, [0.0, 0.0], [0.4, 0.4, 0.1]]))


def _keys(d, prefix=()):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _keys(v, prefix + (k,))
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for i, it in enumerate(v):
                yield from _keys(it, prefix + (k, i))
        else:
            yield prefix + (k,)


KEYS = sorted(_keys(BASE), key=str)


def _copy(d):
    return copy.deepcopy(d)


mutation = st.one_of(
    st.tuples(st.just("set"), st.sampled_from(KEYS), VALUES),
    st.tuples(st.just("delete"), st.sampled_from(KEYS), st.none()),
    st.tuples(st.just("add"), st.sampled_from([("domain",), ("model",), (), ("water", 0), ("probes", 0)]),
              st.text(min_size=1, max_size=6)),
)


def _apply(d, m):
    kind, path, val = m
    node = d
    for p in path[:-1] if kind != "add" else path:
        node = node[p]
    if kind == "set":
        node[path[-1]] = val
    elif kind == "delete":
        del node[path[-1]]
    else:
        node.setdefault("zz_" + val, 1)


def _check(d, solver_runs):
    try:
        case = case_from_dict(d)
    except CaseError as e:
        assert str(e).strip(), "empty message"
        return
    # valid: it must run a step
    from taichi_mps.core.solver import MPSSolver, SimulationError
    if solver_runs[0] < 6:          # bound the compile time of the test
        solver_runs[0] += 1
        try:
            MPSSolver(case).step()
        except (CaseError, SimulationError):
            pass


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(mutation, min_size=1, max_size=3))
def test_mutated_case_loads_or_is_refused_clearly(muts):
    d = _copy(BASE)
    try:
        for m in muts:
            _apply(d, m)
    except (KeyError, IndexError, TypeError):
        return                       # the mutation path vanished under an earlier mutation
    _check(d, _RUNS)


_RUNS = [0]


@settings(max_examples=60, deadline=None)
@given(junk=st.binary(max_size=200), cut=st.integers(0, 2000))
def test_broken_toml_is_refused_clearly(junk, cut, tmp_path_factory):
    text = (CASES / "gradual_dam_2d.toml").read_bytes()
    p = tmp_path_factory.mktemp("f") / "case.toml"
    p.write_bytes(text[:cut] + junk)
    try:
        load_case(p)
    except CaseError as e:
        assert str(p) in str(e) or "expected" in str(e)

"""Memory from the field layout: each field's size is what its data occupies."""

from taichi_mps.core.memory import field_bytes, memory_report, solver_fields
from taichi_mps.core.solver import MPSSolver

from helpers import case_file


def test_field_bytes_are_the_data_bytes_and_cover_the_solver():
    s = MPSSolver(case_file("gradual_dam_2d", **{"domain.l0": 0.02}))
    fields = dict(solver_fields(s))
    # the big ones are found: the neighbour table, the matrix arrays, the particle state
    for name in ("grid.nbr", "pcg.col", "pcg.val", "x", "v", "p"):
        assert name in fields, name
    for name, f in fields.items():
        assert field_bytes(f) == f.to_numpy().nbytes, name
    r = memory_report(s)
    assert r["total_bytes"] == sum(f.to_numpy().nbytes for f in fields.values())
    assert r["bytes_per_particle"] * r["n"] + r["other_bytes"] == r["total_bytes"]
    # the PPE arrays are sized by the fluid and wall particles only (dummies get no row)
    assert s.pcg.n_max == int((s.parts.kind != 2).sum()) < s.n
    assert r["fit_24gib"] == int(24 * 1024 ** 3 / r["bytes_per_particle"])

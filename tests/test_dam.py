"""Dam withdrawal (eq. 9): exact crest drop and triangular speed profile."""
import numpy as np
import pytest

from taichi_mps.core.dam import DamMotion
from taichi_mps.core.solver import MPSSolver

from helpers import case_file


@pytest.mark.parametrize("T", [0.2, 0.5, 0.9])
def test_crest_falls_by_exactly_zdd_at_T(T):
    d = DamMotion(T, 0.2)
    assert d.drop(T) == 0.2 and d.drop(2 * T) == 0.2 and d.drop(0.0) == 0.0
    assert d.vmax == pytest.approx(2 * 0.2 / T, rel=1e-15)
    # triangular profile: 0 at 0 and T, V_max at T/2, linear in between
    assert d.speed(0.0) == 0.0 and d.speed(T) == pytest.approx(0.0, abs=1e-12)
    assert d.speed(T / 2) == pytest.approx(d.vmax, rel=1e-14)
    assert d.speed(T / 4) == pytest.approx(d.vmax / 2, rel=1e-14)
    assert d.speed(3 * T / 4) == pytest.approx(d.vmax / 2, rel=1e-14)
    assert d.speed(1.01 * T) == 0.0
    # the drop is the integral of the speed (Simpson on the quadratic pieces is exact)
    t = np.linspace(0, T, 2001)
    v = np.array([d.speed(s) for s in t])
    simpson = (t[1] - t[0]) / 3 * (v[0] + v[-1] + 4 * v[1:-1:2].sum() + 2 * v[2:-1:2].sum())
    assert simpson == pytest.approx(0.2, rel=1e-12)
    for s in np.linspace(0, T, 37):
        tt = np.linspace(0, s, 2001)
        vv = np.array([d.speed(q) for q in tt])
        assert d.drop(s) == pytest.approx(np.trapz(vv, tt) if hasattr(np, "trapz") else np.trapezoid(vv, tt),
                                          abs=1e-6)


def test_instantaneous_dam_is_gone_at_t0():
    d = DamMotion(0.0, 0.2)
    assert d.instantaneous and d.drop(0.0) == 0.2 and d.speed(0.0) == 0.0
    s = MPSSolver(case_file("dam_break_2d", **{"domain.l0": 0.01}))
    act = s.active.to_numpy().astype(bool)
    assert act[~s.parts.is_dam].all()
    # the plate is gone above the floor; its part inside the floor layers stays as floor
    y = s.parts.x[:, 1]
    np.testing.assert_array_equal(act[s.parts.is_dam], y[s.parts.is_dam] - 0.2 >= -s.const.sink)


def test_dam_particles_follow_the_prescribed_motion():
    case = case_file("gradual_dam_2d", **{"domain.l0": 0.01, "dam.T": 0.01})
    s = MPSSolver(case)
    y0 = s.parts.x[s.parts.is_dam, 1]
    for _ in range(50):                  # to t = T / 2
        s.step()
    y = s.x.to_numpy()[s.parts.is_dam, 1]
    act = s.active.to_numpy().astype(bool)[s.parts.is_dam]
    drop = s.dam.drop(s.t)
    assert drop == pytest.approx(0.1, rel=1e-9)
    np.testing.assert_allclose(y[act], y0[act] - drop, atol=1e-12)
    np.testing.assert_array_equal(act, y0 - drop >= -s.const.sink)   # through the floor layers: deactivated
    for _ in range(60):                  # past T: only the part that now fills the floor is left
        s.step()
    x = s.x.to_numpy()[s.parts.is_dam]
    act = s.active.to_numpy().astype(bool)[s.parts.is_dam]
    assert act.any() and np.all(x[act, 1] < 0) and np.all(x[act, 1] > -s.const.sink)
    np.testing.assert_allclose(x[act, 1], y0[act] - 0.2, atol=1e-12)


@pytest.mark.parametrize("name", ["gradual_dam_2d", "gradual_dam_3d"])
def test_sunk_dam_fills_exactly_the_floor_it_replaced(name):
    """Once the plate has sunk by its height, its part inside the floor layers and the tank
    particles together are exactly the tank's wall lattice without a dam: no hole (water ran
    out through one at the plate's foot next to the 3D side walls) and no doubled site."""
    from taichi_mps.core.geometry import build_particles, tank_particles
    from taichi_mps.core.kinds import FLUID
    case = case_file(name, **{"domain.l0": 0.02})
    l0 = case.domain.l0
    sink = (case.domain.wall_layers + case.domain.dummy_layers) * l0
    parts = build_particles(case)
    x = parts.x.copy()
    x[parts.is_dam, 1] -= case.dam.height
    keep = (parts.kind != FLUID) & (~parts.is_dam | (x[:, 1] > -sink))
    sites = np.rint(x[keep] / l0 - 0.5).astype(int)
    full = np.rint(tank_particles(case)[0] / l0 - 0.5).astype(int)
    assert len(np.unique(sites, axis=0)) == len(sites)
    assert set(map(tuple, sites)) == set(map(tuple, full))


@pytest.mark.parametrize("name", ["gradual_dam_2d", "gradual_dam_3d"])
def test_wall_normals_point_into_the_water_from_every_face(name):
    """geometry.wall_normals (model.wall_divergence = 'normal'), exact on the lattice: +y on the floor,
    +x / -x on the left and right walls, +z / -z on the 3D side walls, the unit diagonal at an edge;
    on the dam plate -x on its upstream face, +x on its downstream face and +y on its crest, the
    diagonal at the crest's edges; unit length on every wall particle, zero elsewhere."""
    from taichi_mps.core.geometry import build_particles, wall_normals
    from taichi_mps.core.kinds import WALL
    case = case_file(name, **{"domain.l0": 0.02})
    parts = build_particles(case)
    n = wall_normals(case, parts)
    x, wall, dam = parts.x, parts.kind == WALL, parts.is_dam
    D = case.domain.dim
    lo, hi = (np.asarray(b, float) for b in case.tank_box())
    np.testing.assert_allclose(np.linalg.norm(n[wall], axis=1), 1.0, atol=1e-12)
    assert np.all(n[~wall] == 0.0)

    def inside(a):          # strictly within the tank's extent along every axis but a
        m = np.ones(len(x), bool)
        for b in range(D):
            if b != a:
                m &= (x[:, b] > lo[b]) & (x[:, b] < hi[b])
        return m

    tank = wall & ~dam
    for a in range(D):
        for side, sign in ((x[:, a] < lo[a], 1.0), (x[:, a] > hi[a], -1.0)):
            sel = tank & side & inside(a)
            if a == 1 and sign < 0:
                continue                     # the open top has no wall
            assert sel.any()
            np.testing.assert_allclose(n[sel], np.broadcast_to(sign * np.eye(D)[a], (sel.sum(), D)), atol=1e-12)
    h = 0.5 * case.domain.l0
    edge = tank & (np.abs(x[:, 0] - (lo[0] - h)) < 1e-9) & (np.abs(x[:, 1] - (lo[1] - h)) < 1e-9)
    if D == 3:
        edge &= (x[:, 2] > lo[2]) & (x[:, 2] < hi[2])             # along the edge, off the 3D corners
    assert edge.any()
    expected = np.zeros(D)
    expected[:2] = 2 ** -0.5
    np.testing.assert_allclose(n[edge], np.broadcast_to(expected, (edge.sum(), D)), atol=1e-12)
    l0, x0, x1, top = case.domain.l0, case.dam.x, case.dam_face_x, case.dam.height
    dw = dam & wall
    up = dw & (np.abs(x[:, 0] - (x0 + 0.5 * l0)) < 1e-9) & (x[:, 1] < top - l0)
    down = dw & (np.abs(x[:, 0] - (x1 - 0.5 * l0)) < 1e-9) & (x[:, 1] < top - l0)
    crest = dw & (np.abs(x[:, 1] - (top - 0.5 * l0)) < 1e-9) & (x[:, 0] > x0 + l0) & (x[:, 0] < x1 - l0)
    for sel, vec in ((up, -np.eye(D)[0]), (down, np.eye(D)[0]), (crest, np.eye(D)[1])):
        assert sel.any()
        np.testing.assert_allclose(n[sel], np.broadcast_to(vec, (sel.sum(), D)), atol=1e-12)
    ce = dw & (np.abs(x[:, 1] - (top - 0.5 * l0)) < 1e-9) & (np.abs(x[:, 0] - (x0 + 0.5 * l0)) < 1e-9)
    e2 = np.zeros(D)
    e2[0], e2[1] = -2 ** -0.5, 2 ** -0.5
    assert ce.any()
    np.testing.assert_allclose(n[ce], np.broadcast_to(e2, (ce.sum(), D)), atol=1e-12)


@pytest.mark.parametrize("name", ["gradual_dam_2d", "gradual_dam_3d"])
def test_sealed_slot_mirrors_water_below_the_floor_at_the_plate(name):
    """dam.seal, exact: a fluid particle below the floor within [dam.x - l0, x_face + l0] goes to its
    mirror image above the floor with its downward velocity removed; one below the floor outside
    that band, or above the floor in it, is left as it was."""
    from taichi_mps.core.kinds import FLUID
    s = MPSSolver(case_file(name, **{"domain.l0": 0.02, "dam.seal": True}))
    l0, x0, x1 = s.case.domain.l0, s.case.dam.x, s.case.dam_face_x
    x, v = s.x.to_numpy(), s.v.to_numpy()
    fl = np.flatnonzero(s.parts.kind == FLUID)[:5]
    spots = [(x0 - 0.5 * l0, -0.3 * l0, -0.7), (x1 + 0.9 * l0, -0.1 * l0, 0.4),
             (0.5 * (x0 + x1), -0.25 * l0, -1.0), (x0 - 1.5 * l0, -0.3 * l0, -0.7), (x0, 0.2 * l0, -0.7)]
    for i, (px, py, vy) in zip(fl, spots):
        x[i, 0], x[i, 1] = px, py
        v[i, 0], v[i, 1] = 0.25, vy
    s.x.from_numpy(x)
    s.v.from_numpy(v)
    s._seal_slot()
    xs, vs = s.x.to_numpy(), s.v.to_numpy()
    for i in fl[:3]:                                      # in the band, below the floor: put back
        assert xs[i, 1] == -x[i, 1] and xs[i, 0] == x[i, 0]  # (x, v as stored, in the case's precision)
        assert vs[i, 1] == max(v[i, 1], 0) and vs[i, 0] == v[i, 0]
    for i in fl[3:]:                                      # outside the band, or above the floor: untouched
        np.testing.assert_array_equal(xs[i], x[i])
        np.testing.assert_array_equal(vs[i], v[i])
    others = np.setdiff1d(np.arange(len(x)), fl)
    np.testing.assert_array_equal(xs[others], x[others])


def test_sealed_slot_keeps_the_water_above_the_floor_through_the_withdrawal():
    """The main job's scene at l0 = 0.004 with T = 0.4 s, to t = 0.3 s (the plate at its fastest at
    0.2 s), with the defaults, which seal the slot: no fluid particle is ever below the floor at the
    plate's seams, read after every step, and none has left the tank. With dam.seal = false water
    runs down the seam at the plate's upstream face from t = 0.14 s in this scene (docs/model.md,
    The dam's slot)."""
    from taichi_mps.core.kinds import FLUID
    s = MPSSolver(case_file("gradual_dam_2d", **{"domain.l0": 0.004, "dam.T": 0.4}))
    assert s.const.dam_seal
    fl = s.parts.kind == FLUID
    lo, hi = s.const.slot_lo, s.const.slot_hi
    worst = 0.0
    while s.t < 0.3:
        out = s.step()
        x = s.x.to_numpy()[fl]
        band = (x[:, 0] >= lo) & (x[:, 0] <= hi)
        worst = min(worst, float(x[band, 1].min(initial=0.0)))
        assert out["n_escaped"] == 0
    assert worst >= 0.0


def test_sealed_plate_below_the_floor_is_at_rest():
    """dam.seal, exact: the plate's particles below the floor stand in for the floor, so their
    velocity (v and u*) is zero, while those above it keep the prescribed -V_d(t) (eq. 9)."""
    s = MPSSolver(case_file("gradual_dam_2d", **{"domain.l0": 0.01, "dam.T": 0.01, "dam.seal": True}))
    for _ in range(30):                  # mid-withdrawal: part of the plate is below the floor
        s.step()
    dam = s.parts.is_dam & s.active.to_numpy().astype(bool)
    y = s.x.to_numpy()[dam, 1]
    for f in (s.v, s.vstar):
        vy = f.to_numpy()[dam, 1]
        assert (y < 0).any() and (y >= 0).any()
        np.testing.assert_array_equal(vy[y < 0], 0.0)
        np.testing.assert_allclose(vy[y >= 0], -s.dam.speed(s.t), rtol=1e-12)
        assert s.dam.speed(s.t) > 0

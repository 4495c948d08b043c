"""Building blocks against exact values: kernel, n0 and lambda0, lattice operators."""
import numpy as np
import pytest
import taichi as ti

from taichi_mps.core.operators import lambda0_lattice, n0_lattice, weight, w_ti
from taichi_mps.core.solver import MPSSolver

from helpers import block_case


def W(r, re):
    return re / (0.85 * r + 0.15 * re) - 1.0


def test_kernel_values_and_cutoff():
    re = 2.1
    assert weight(0.0, re) == pytest.approx(1 / 0.15 - 1, rel=1e-15)
    assert weight(1.0, re) == pytest.approx(2.1 / (0.85 + 0.315) - 1, rel=1e-15)
    assert weight(re, re) == 0.0                       # cut-off is exclusive
    assert weight(re + 1e-9, re) == 0.0
    assert weight(re * (1 - 1e-12), re) == pytest.approx(0.0, abs=1e-10)   # continuous at re
    r = np.linspace(0, re, 50, endpoint=False)
    assert np.all(np.diff(weight(r, re)) < 0)          # strictly decreasing inside


def test_kernel_taichi_equals_numpy():
    rs = np.linspace(0, 4, 41)
    out = ti.field(ti.f64, len(rs))
    rf = ti.field(ti.f64, len(rs))
    rf.from_numpy(rs)

    @ti.kernel
    def k():
        for i in range(len(rs)):
            out[i] = w_ti(rf[i], 3.1)
    k()
    np.testing.assert_allclose(out.to_numpy(), weight(rs, 3.1), rtol=0, atol=1e-15)


def test_n0_lambda0_2d_equal_hand_lattice_sums():
    # re = 2.1: 4 neighbours at 1, 4 at sqrt 2, 4 at 2 (sqrt 5 > 2.1)
    n0 = 4 * (W(1, 2.1) + W(2 ** 0.5, 2.1) + W(2, 2.1))
    assert n0_lattice(2, 2.1) == pytest.approx(n0, rel=1e-14)
    # re = 3.1: distances^2 1,2,4,5,8,9 with multiplicities 4,4,4,8,4,4
    d2m = [(1, 4), (2, 4), (4, 4), (5, 8), (8, 4), (9, 4)]
    s = sum(m * W(d ** 0.5, 3.1) for d, m in d2m)
    s2 = sum(m * W(d ** 0.5, 3.1) * d for d, m in d2m)
    assert n0_lattice(2, 3.1) == pytest.approx(s, rel=1e-14)
    assert lambda0_lattice(2, 3.1) == pytest.approx(s2 / s, rel=1e-14)
    # scaling with l0: n0 is dimensionless, lambda0 scales as l0^2
    assert n0_lattice(2, 0.0062, 0.002) == pytest.approx(s, rel=1e-12)
    assert lambda0_lattice(2, 0.0062, 0.002) == pytest.approx(s2 / s * 4e-6, rel=1e-12)


def test_n0_3d_equal_hand_lattice_sum():
    # re = 2.1 in 3D: 6 at 1, 12 at sqrt 2, 8 at sqrt 3, 6 at 2
    n0 = 6 * W(1, 2.1) + 12 * W(2 ** 0.5, 2.1) + 8 * W(3 ** 0.5, 2.1) + 6 * W(2, 2.1)
    assert n0_lattice(3, 2.1) == pytest.approx(n0, rel=1e-14)


# (precision, relative tolerance of a lattice sum): f64 round-off; f32 has 24 bits, and the sums
# take 12-20 terms of order 1, so 1e-5 relative; the Laplacian of r^2 differences values of order
# (0.3 m)^2 over l0 = 0.01 m, which costs f32 more digits (measured 1.4e-4; 5e-4)
PRECISIONS = {"f64": dict(n=1e-12, lap=1e-9), "f32": dict(n=1e-5, lap=5e-4)}


@pytest.fixture(scope="module", params=sorted(PRECISIONS))
def block_solver(request):
    # a 0.2 x 0.2 block well inside the tank: interior particles have full lattice supports
    case = block_case([0.1, 0.1], [0.3, 0.3], l0=0.01, solver__precision=request.param,
                      solver__cg_tol=1e-10 if request.param == "f64" else 1e-6)
    s = MPSSolver(case)
    s.tol = PRECISIONS[request.param]
    return s


def interior(s, margin):
    x = s.parts.x
    fl = s.parts.kind == 0
    return fl & np.all((x > 0.1 + margin) & (x < 0.3 - margin), axis=1)


def test_number_density_of_interior_particle_is_n0(block_solver):
    s = block_solver
    nd, _ = s.surface_at_rest()
    sel = interior(s, 2.2 * s.l0)
    assert sel.sum() > 50
    np.testing.assert_allclose(nd[sel], s.const.n0, rtol=s.tol["n"])


def test_laplacian_of_r2_is_2d_on_lattice(block_solver):
    s = block_solver
    x = s.parts.x
    lap, _ = s.operators_of((x ** 2).sum(axis=1))
    sel = interior(s, 3.2 * s.l0)
    # exact on a perfect lattice (the odd terms cancel pairwise): round-off only
    np.testing.assert_allclose(lap[sel], 2 * s.dim, rtol=s.tol["lap"])


@pytest.mark.parametrize("form", ["sum", "min"])
@pytest.mark.parametrize("weight_kind", ["paper", "sqrt"])
def test_gradient_of_linear_field_is_its_slope(form, weight_kind):
    case = block_case([0.1, 0.1], [0.3, 0.3], l0=0.01, model__gradient=form, model__gradient_weight=weight_kind)
    s = MPSSolver(case)
    x = s.parts.x
    slope = np.array([300.0, -700.0])
    phi = 1000.0 + x @ slope            # positive everywhere: no clipping
    _, grad = s.operators_of(phi)
    sel = interior(s, 2.4 * s.l0)
    # exact on a lattice: C sum r r^T g(r) = I (C = D/n0 for the paper's weight) and
    # sum r g(r) = 0 by symmetry
    np.testing.assert_allclose(grad[sel], np.broadcast_to(slope, grad[sel].shape), rtol=1e-9)


@pytest.mark.parametrize("precision, rtol", [("f64", 1e-9), ("f32", 1e-4)])
def test_mirror_surface_gradient_holds_the_top_layer_of_a_hydrostatic_block(precision, rtol):
    """P = rho g (y_top - y) on a lattice block, zero on its top layer. On a top-layer particle the
    sum gradient sees only the half lattice below: exactly -rho g / 2 along y ('plain'). Mirrored
    neighbours above double the normal component: -rho g, the hydrostatic balance ('mirror').
    Interior particles are the same in both. Tolerance: round-off of the lattice sums (f32: 1e-4)."""
    rho_g = 1000.0 * 9.81
    res = {}
    for mode in ("plain", "mirror"):
        case = block_case([0.1, 0.1], [0.3, 0.3], l0=0.01, model__surface_gradient=mode, solver__cg_tol=1e-6,
                          solver__precision=precision)
        s = MPSSolver(case)
        x = s.parts.x
        fl = s.parts.kind == 0
        y_top = x[fl, 1].max()
        grad = s.gradient_at_rest(np.where(fl, rho_g * (y_top - x[:, 1]), 0.0))
        top = fl & (x[:, 1] > y_top - 0.5 * s.l0) & (x[:, 0] > 0.1 + 2.4 * s.l0) & (x[:, 0] < 0.3 - 2.4 * s.l0)
        inner = interior(s, 2.4 * s.l0)
        assert top.sum() == 16 and inner.sum() > 100
        np.testing.assert_allclose(grad[inner], np.broadcast_to([0.0, -rho_g], grad[inner].shape),
                                   rtol=rtol, atol=rtol * rho_g)
        res[mode] = grad[top]
    np.testing.assert_allclose(res["plain"], np.broadcast_to([0.0, -rho_g / 2], res["plain"].shape),
                               rtol=rtol, atol=rtol * rho_g)
    np.testing.assert_allclose(res["mirror"], np.broadcast_to([0.0, -rho_g], res["mirror"].shape),
                               rtol=rtol, atol=rtol * rho_g)


@pytest.mark.parametrize("precision, rtol", [("f64", 1e-9), ("f32", 1e-4)])
def test_gradient_self_term_scales_a_particles_own_pressure_under_the_surface(precision, rtol):
    """model.gradient_self = s: the 'sum' gradient is C (sum P_j r_ij g + s P_i sum r_ij g). On a
    lattice block with P = rho g (y_top - y), an interior particle (full neighbourhood, sum r_ij g = 0)
    reads exactly -rho g for every s. A particle of the row under the top one misses its neighbours
    two rows up, so sum r_ij g points down; its gradient differs from the s = 0 one by exactly
    s C P_i sum r_ij g, the lattice sum computed here in numpy. Tolerance: round-off of the lattice
    sums (f32: 1e-4)."""
    from taichi_mps.core.operators import gradient_constant, gradient_weight, lattice_offsets
    rho_g = 1000.0 * 9.81
    grads = {}
    for sv in (1.0, 0.5, 0.0):
        case = block_case([0.1, 0.1], [0.3, 0.3], l0=0.01, model__gradient_self=sv, solver__cg_tol=1e-6,
                          solver__precision=precision)
        s = MPSSolver(case)
        x, l0 = s.parts.x, s.l0
        fl = s.parts.kind == 0
        y_top = x[fl, 1].max()
        P = np.where(fl, rho_g * (y_top - x[:, 1]), 0.0)
        grad = s.gradient_at_rest(P)
        inner = interior(s, 2.4 * l0)
        assert inner.sum() > 100
        np.testing.assert_allclose(grad[inner], np.broadcast_to([0.0, -rho_g], grad[inner].shape),
                                   rtol=rtol, atol=rtol * rho_g)
        second = fl & (np.abs(x[:, 1] - (y_top - l0)) < 0.25 * l0) & (x[:, 0] > 0.1 + 2.4 * l0) \
            & (x[:, 0] < 0.3 - 2.4 * l0)
        assert second.sum() == 16
        grads[sv] = (grad[second], P[second])
    re = case.re_grad
    d = lattice_offsets(2, re, 1.0)
    d = d[d[:, 1] <= 1.0]                                   # the row above is the top row; none beyond
    r = np.linalg.norm(d, axis=1)
    b = gradient_constant(2, "sqrt", re) / l0 * (d * gradient_weight("sqrt", r, re)[:, None]).sum(axis=0)
    assert b[1] < 0 and abs(b[0]) < 1e-12
    g0, p_i = grads[0.0]
    for sv in (1.0, 0.5):
        np.testing.assert_allclose(grads[sv][0] - g0, sv * p_i[:, None] * b[None, :], rtol=10 * rtol,
                                   atol=rtol * rho_g)


@pytest.mark.parametrize("s_self", [1.0, 0.5])
def test_lagged_surface_pressure_puts_the_zero_half_a_spacing_above_the_top_layer(s_self):
    """model.surface_pressure = 'lagged' on a lattice block at rest whose pressure is
    rho g (y_top + l0/2 - y) (zero at the water's surface, half a spacing above the top layer's
    centres): each top-layer particle's Dirichlet value is (l0/2)(-dP/dy) of its own sum gradient
    C sum (P_j + s P_i) r_ij g, s = model.gradient_self. On the half lattice below it that gradient is
    the lattice sum computed here in numpy (0.909 rho g in 2D at re_grad = 2.3 with s = 1, where P = 0
    on the top layer gives exactly rho g / 2; 0.807 rho g with s = 0.5), and the rows of the layer
    below carry w P_s of those neighbours on their right-hand side. Tolerance: round-off of the
    lattice sums."""
    from taichi_mps.core.operators import gradient_constant, gradient_weight, lattice_offsets
    rho_g = 1000.0 * 9.81
    case = block_case([0.1, 0.1], [0.3, 0.3], l0=0.01, model__surface_pressure="lagged",
                      model__gradient_self=s_self)
    s = MPSSolver(case)
    x, l0 = s.parts.x, s.l0
    fl = s.parts.kind == 0
    y_top = x[fl, 1].max()
    s.p.from_numpy(np.where(fl, rho_g * (y_top + 0.5 * l0 - x[:, 1]), 0.0))
    s.surface_at_rest()
    s.assemble(s.dt)
    top = fl & (x[:, 1] > y_top - 0.5 * l0) & (x[:, 0] > 0.1 + 2.4 * l0) & (x[:, 0] < 0.3 - 2.4 * l0)
    assert top.sum() == 16
    re = case.re_grad
    d = lattice_offsets(2, re)
    below = d[:, 1] <= 0
    r = np.linalg.norm(d[below], axis=1)
    pj = 0.5 - d[below, 1]                          # P / (rho g l0) of the neighbours; 0.5 at the particle
    dpdy = gradient_constant(2, "sqrt", re) * ((0.5 * s_self + pj) * d[below, 1] * gradient_weight("sqrt", r, re)).sum()
    assert dpdy == pytest.approx({1.0: -0.909, 0.5: -0.807}[s_self], abs=1e-3)
    np.testing.assert_allclose(s.p_surf.to_numpy()[top], 0.5 * l0 * rho_g * -dpdy, rtol=1e-9)
    # a row just under the top layer: its right-hand side exceeds the zero-surface model's by the
    # sum of w P_s over its Dirichlet neighbours
    zero = MPSSolver(block_case([0.1, 0.1], [0.3, 0.3], l0=0.01, model__surface_pressure="zero",
                                model__gradient_self=s_self))
    zero.p.from_numpy(s.p.to_numpy())
    zero.surface_at_rest()
    zero.assemble(zero.dt)
    row_l, row_z = s.row_of.to_numpy(), zero.row_of.to_numpy()
    under = np.flatnonzero(fl & (np.abs(x[:, 1] - (y_top - l0)) < 0.1 * l0) & (np.abs(x[:, 0] - 0.2) < 0.6 * l0))
    i = int(under[0])
    assert row_l[i] >= 0 and row_z[i] >= 0
    db = s.pcg.b.to_numpy()[row_l[i]] - zero.pcg.b.to_numpy()[row_z[i]]
    dist = np.linalg.norm(x - x[i], axis=1)
    nb = (s.surf.to_numpy() == 1) & (dist < case.model.re_lap * l0) & (dist > 0) & fl
    from taichi_mps.core.operators import weight
    want = (s.const.c_lap * weight(dist[nb], case.model.re_lap * l0) * s.p_surf.to_numpy()[nb]).sum()
    assert want > 0
    np.testing.assert_allclose(db, want, rtol=1e-9)
    # after the solve the surface particles hold their Dirichlet values, the rows their solution
    s.solve_pressure(s.dt)
    np.testing.assert_array_equal(s.p.to_numpy()[top], s.p_surf.to_numpy()[top])


def test_normal_surface_pressure_reads_the_fall_along_the_outward_normal():
    """model.surface_pressure = 'normal' takes the lagged value along the surface particle's outward
    normal e = F/|F| (eq. 8) instead of +y. On a floating lattice block whose pressure falls towards
    its right face, rho g (x_right + l0/2 - x), the right face's middle particles (F along +x by the
    lattice's symmetry) read (l0/2)(-dP/dx): by the square lattice's x <-> y symmetry the same lattice
    sum as the top layer's under a vertical fall (0.807 rho g at s = 0.5, the default). 'lagged'
    reads only -dP/dy there, zero to round-off; on the top layer under the vertical fall 'normal'
    gives 'lagged''s values. Tolerance: round-off of the lattice sums."""
    from taichi_mps.core.operators import gradient_constant, gradient_weight, lattice_offsets
    rho_g = 1000.0 * 9.81

    def surface_values(mode, axis, tilt=0.0):
        """P_s of the middle particles of the block's upper face along axis, under a pressure falling
        towards it, plus tilt rho g (x_other - 0.1) >= 0 along the face."""
        case = block_case([0.1, 0.1], [0.3, 0.3], l0=0.01, model__surface_pressure=mode)
        s = MPSSolver(case)
        x, l0 = s.parts.x, s.l0
        fl = s.parts.kind == 0
        top = x[fl, axis].max()
        other = 1 - axis
        s.p.from_numpy(np.where(fl, rho_g * (top + 0.5 * l0 - x[:, axis] + tilt * (x[:, other] - 0.1)), 0.0))
        s.surface_at_rest()
        s.assemble(s.dt)
        face = fl & (x[:, axis] > top - 0.5 * l0) & (x[:, other] > 0.1 + 2.4 * l0) & (x[:, other] < 0.3 - 2.4 * l0)
        assert face.sum() == 16 and (s.surf.to_numpy()[face] == 1).all()
        return s.p_surf.to_numpy()[face], case, l0

    re = block_case([0.1, 0.1], [0.3, 0.3]).re_grad
    d = lattice_offsets(2, re)
    below = d[:, 1] <= 0
    r = np.linalg.norm(d[below], axis=1)
    s_self = block_case([0.1, 0.1], [0.3, 0.3]).model.gradient_self
    dpdy = gradient_constant(2, "sqrt", re) * ((0.5 * s_self + 0.5 - d[below, 1]) * d[below, 1]
                                               * gradient_weight("sqrt", r, re)).sum()
    assert s_self == 0.5 and dpdy == pytest.approx(-0.807, abs=1e-3)
    side_n, _, l0 = surface_values("normal", 0)
    np.testing.assert_allclose(side_n, 0.5 * l0 * rho_g * -dpdy, rtol=1e-9)
    side_l, _, _ = surface_values("lagged", 0)
    np.testing.assert_allclose(side_l, 0.0, atol=1e-9 * rho_g * l0)
    top_n, _, _ = surface_values("normal", 1)
    top_l, _, _ = surface_values("lagged", 1)
    np.testing.assert_allclose(top_n, top_l, rtol=1e-12)
    np.testing.assert_allclose(top_n, 0.5 * l0 * rho_g * -dpdy, rtol=1e-9)
    # a fall along the surface (here as steep as the vertical one) is not read: the top layer's normal
    # is +y, so 'normal' still equals 'lagged' there (a reading of |grad P| would be about 1.4 times it)
    tilt_n, _, _ = surface_values("normal", 1, tilt=1.0)
    tilt_l, _, _ = surface_values("lagged", 1, tilt=1.0)
    np.testing.assert_allclose(tilt_n, tilt_l, rtol=1e-12)
    assert (tilt_n > 0).all()


@pytest.mark.parametrize("beta", [0.1, 0.5])
def test_entry_relaxation_removes_a_share_of_the_divergence_carried_in_from_the_surface(beta):
    """model.entry_relaxation = beta_e on a block converging at a uniform rate (u = -a (x - x_c), so
    div u = -2a inside): a particle that was free-surface (P = 0) at the last step and is an unknown
    now takes beta_e of its divergence into the source and carries the rest; one that was already an
    unknown removes its carried divergence less (1 - beta_e) of it; a surface particle carries
    nothing. Compared with the same block without the option, which takes div u* whole. Tolerance:
    round-off of (1 - beta_e) div against beta_e div."""
    kw = dict(l0=0.01)
    on = MPSSolver(block_case([0.1, 0.1], [0.3, 0.3], model__entry_relaxation=beta, **kw))
    off = MPSSolver(block_case([0.1, 0.1], [0.3, 0.3], **kw))
    x = on.parts.x
    fl = on.parts.kind == 0
    v = np.where(fl[:, None], -3.0 * (x - 0.2), 0.0)
    came = fl & (np.arange(len(x)) % 3 == 0)            # were free-surface particles at the last step
    carry = np.where(fl & ~came, 0.4, 0.0)              # carried divergence of the others [1/s]
    for s in (on, off):
        s.v.from_numpy(v.astype(s.np_real))
    on.was_free.from_numpy(came.astype(np.int32))
    on.div_carry.from_numpy(carry)
    _, surf = off.surface_at_rest()
    _, surf_on = on.surface_at_rest()
    np.testing.assert_array_equal(surf, surf_on)
    d_off, d_on = off.div.to_numpy(), on.div.to_numpy()
    inner = fl & ~surf
    assert np.all(d_off[inner & (np.abs(x[:, 0] - 0.2) < 0.05) & (np.abs(x[:, 1] - 0.2) < 0.05)] < -5.0)
    entered, stayed = inner & came, inner & ~came
    assert entered.sum() > 20 and stayed.sum() > 20
    np.testing.assert_allclose(d_on[entered], beta * d_off[entered], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(on.div_carry.to_numpy()[entered], (1 - beta) * d_off[entered], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(d_on[stayed], d_off[stayed] - (1 - beta) * 0.4, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(on.div_carry.to_numpy()[stayed], (1 - beta) * 0.4, rtol=1e-12)
    np.testing.assert_array_equal(on.div_carry.to_numpy()[fl & surf], 0.0)
    np.testing.assert_array_equal(on.was_free.to_numpy()[fl], surf[fl].astype(np.int32))


def test_free_surface_flags_mark_the_outer_layer_only(block_solver):
    s = block_solver
    _, surf = s.surface_at_rest()
    x = s.parts.x
    fl = s.parts.kind == 0
    outer = fl & np.any((x < 0.1 + s.l0) | (x > 0.3 - s.l0), axis=1)
    assert outer.sum() == 4 * 20 - 4
    np.testing.assert_array_equal(surf[fl], outer[fl])


def test_neighbour_count_surface_criterion():
    # a 3 x 3 block floating mid-tank: its centre has 8 of the lattice's 12 neighbours within
    # re_n = 2.1 l0, n*/n0 = 0.97 (just at the threshold) and F = 0 by symmetry, so the n*/F test
    # keeps it interior; model.surface_count = 0.7 (8 < 0.7 x 12) flags it
    from helpers import block_case
    from taichi_mps.core.solver import MPSSolver
    flags = {}
    for frac in (0.0, 0.7):
        s = MPSSolver(block_case((0.2, 0.2), (0.23, 0.23), l0=0.01, model__surface_count=frac))
        nd, surf = s.surface_at_rest()
        x = s.x.to_numpy()
        c = int(np.argmin(np.linalg.norm(x - [0.215, 0.215], axis=1)))
        flags[frac] = bool(surf[c])
    assert flags == {0.0: False, 0.7: True}


def test_interior_neighbour_surface_criterion():
    # the same 3 x 3 block: its centre is interior by the n*/F test, but all 8 of its neighbours are
    # flagged surface, so model.surface_interior_min = 1 flags it too; in the 0.2 x 0.2 block on the
    # floor every interior particle has at least 5 interior fluid neighbours within re_n (four of
    # them exactly 5), so surface_interior_min = 5 leaves its flags as they are and 6 adds those four
    from helpers import block_case
    from taichi_mps.core.solver import MPSSolver
    flags = {}
    for m in (0, 1):
        s = MPSSolver(block_case((0.2, 0.2), (0.23, 0.23), l0=0.01, model__surface_interior_min=m))
        _, surf = s.surface_at_rest()
        c = int(np.argmin(np.linalg.norm(s.x.to_numpy() - [0.215, 0.215], axis=1)))
        flags[m] = bool(surf[c])
    assert flags == {0: False, 1: True}
    got = {}
    for m in (0, 5, 6):
        s = MPSSolver(block_case((0.1, 0.0), (0.3, 0.2), l0=0.01, model__surface_interior_min=m))
        got[m] = s.surface_at_rest()[1]
    np.testing.assert_array_equal(got[5], got[0])
    assert got[6].sum() == got[0].sum() + 4


def test_gradient_constants_and_loaded_lattice_stiffness():
    from taichi_mps.core.operators import gradient_constant, lattice_shear_stiffness
    # the paper's constant is D/n0
    assert gradient_constant(2, "paper", 2.1) == pytest.approx(2 / n0_lattice(2, 2.1), rel=1e-12)
    assert gradient_constant(3, "paper", 2.1) == pytest.approx(3 / n0_lattice(3, 2.1), rel=1e-12)
    # 'sqrt' by hand: 2 / sum r^2 g(r) = 2 / sum r sqrt(re/r - 1) over the 2D lattice within 2.3
    rs = [1.0] * 4 + [2 ** 0.5] * 4 + [2.0] * 4 + [5 ** 0.5] * 8     # within 2.3: r = 1, sqrt 2, 2, sqrt 5
    assert gradient_constant(2, "sqrt", 2.3) == pytest.approx(2 / sum(r * (2.3 / r - 1) ** 0.5 for r in rs))
    # a uniformly loaded square lattice: the paper's weight has a mode of negative stiffness
    # (alternate rows sliding), the 'sqrt' weight none (docs/model.md, 'the still tank')
    assert lattice_shear_stiffness(2, "paper", 2.1) == pytest.approx(-0.4136, abs=1e-3)
    assert lattice_shear_stiffness(2, "sqrt", 2.3) > 0.005
    # on the cubic lattice the same radius has a negative mode, 2.47 none (docs/model.md, 'the 3D still tank')
    assert lattice_shear_stiffness(3, "sqrt", 2.3) == pytest.approx(-0.212, abs=2e-3)
    assert lattice_shear_stiffness(3, "sqrt", 2.47) > 0.02


def test_surface_slab_stiffness():
    """The frozen-pressure slab under a free surface (docs/model.md, 'the still tank does not stay still
    for ever'): with the 'sqrt' weight at re_grad = 2.3 its least mode is stable but weak and lives
    near the surface; a larger radius (2.4) or the paper's weight has a growing mode."""
    from taichi_mps.core.operators import surface_slab_stiffness
    k23, top23 = surface_slab_stiffness("sqrt", 2.3)
    assert k23 == pytest.approx(0.0644, abs=1e-3)
    assert 0.3 < top23 < 0.5                      # a third of the mode's energy in the top row
    k24, top24 = surface_slab_stiffness("sqrt", 2.4)
    assert k24 == pytest.approx(-0.107, abs=2e-3)
    assert top24 > 0.8                            # the top row slides
    assert surface_slab_stiffness("sqrt", 2.25)[0] > 0.25      # nearer the sqrt(5) shell: stiffer
    assert surface_slab_stiffness("paper", 2.1)[0] < -5.0      # the paper's weight buckles at depth


def _assemble_at(s, x):
    """Move the particles to x (at rest), then flag the surface and assemble the PPE
    (dt = 1e-4 s); returns the number of rows."""
    s.x.from_numpy(x)
    s.grid.build(s.x, s.active, s.kind)
    s.vstar.copy_from(s.v)
    s.density_surface()
    s.assemble(1e-4)
    return s.pcg.nrows[None]


@pytest.mark.parametrize("source", ["compression", "interior", "full"])
def test_density_source_options_on_an_expanded_block(source):
    # a resting block stretched by 4 %: n* < n0 everywhere and div u* = 0, so each PPE row's
    # right-hand side is the density term alone, gamma rho/dt^2 (n* - n0)/n0 (negative), or 0 where
    # the option drops it: 'compression' everywhere, 'interior' next to surface particles. gamma = 0.01
    # and the incompressible PPE (no memory term on the right), so the density term is all there is
    s = MPSSolver(block_case([0.1, 0.1], [0.3, 0.3], l0=0.01, model__density_source=source,
                             model__gamma=0.01, model__sound_speed_factor=0.0))
    x = s.x.to_numpy()
    fl = s.parts.kind == 0
    x[fl] = 0.2 + (x[fl] - 0.2) * 1.04
    m = _assemble_at(s, x)
    rows = s.part_of.to_numpy()[:m]
    b = s.pcg.b.to_numpy()[:m]
    surf = s.surf.to_numpy().astype(bool)
    xr = x[rows]
    d_surf = np.array([np.min(np.linalg.norm(x[surf] - p, axis=1)) for p in xr])
    deep = (s.parts.kind[rows] == 0) & (d_surf > 2.2 * s.l0)
    near = (s.parts.kind[rows] == 0) & (d_surf < 2.0 * s.l0)
    assert deep.any() and near.any()
    nd = s.nd.to_numpy()[rows]
    expect = 0.01 * 1000 / 1e-8 * (nd - s.const.n0) / s.const.n0       # -src = +gamma rho/dt^2 dn/n0 < 0
    if source == "compression":
        np.testing.assert_allclose(b[deep | near], 0.0, atol=1e-6)
    elif source == "interior":
        np.testing.assert_allclose(b[deep], expect[deep], rtol=1e-9)
        assert np.all(b[deep] < 0)
        np.testing.assert_allclose(b[near], 0.0, atol=1e-6)
    else:
        np.testing.assert_allclose(b[deep | near], expect[deep | near], rtol=1e-9)


@pytest.mark.parametrize("walls", [False, True])
def test_predictor_viscosity_against_a_brute_force_sum(walls):
    """eq. (5) in the predictor, u* = u + dt (2D/(n0 lambda0) sum_j nu_ij (u_j - u_i) W(r_ij) + g), by
    brute force over all pairs within re_lap; nu_ij = nu + nu_art for fluid j, nu + nu_art [walls]
    for wall j (model.artificial_viscosity_walls). A random velocity field on a block at the floor,
    so fluid-wall pairs are in the sum. Exact up to round-off."""
    from helpers import block_case
    from taichi_mps.core.operators import weight
    s = MPSSolver(block_case((0.0, 0.0), (0.1, 0.06), l0=0.01, model__artificial_viscosity=3e-3,
                             model__artificial_viscosity_walls=walls, fluid__nu=1e-3, fluid__gravity=0.0))
    rng = np.random.default_rng(3)
    kind = s.parts.kind
    v = np.zeros((s.n, 2))
    v[kind == 0] = rng.normal(size=((kind == 0).sum(), 2))
    s.v.from_numpy(v)
    x = s.x.to_numpy()
    s.grid.build(s.x, s.active, s.kind)
    dt = 1e-4
    s.predictor(dt, dt)            # no dam: the stage's own entry
    got = s.vstar.to_numpy()[kind == 0]
    want = []
    for i in np.nonzero(kind == 0)[0]:
        r = np.linalg.norm(x - x[i], axis=1)
        near = (r > 0) & (r < s.const.re_lap)
        nu = 1e-3 + 3e-3 * ((kind[near] == 0) | walls)
        lap = s.const.c_lap * ((v[near] - v[i]) * (nu * weight(r[near], s.const.re_lap))[:, None]).sum(axis=0)
        want.append(v[i] + dt * lap)
    # wall pairs are in the sums (fluid particles within re_lap of a wall particle), so the two
    # settings give different sums
    xf, xw = x[kind == 0], x[kind == 1]
    assert (np.linalg.norm(xf[:, None] - xw[None], axis=2) < s.const.re_lap).any()
    np.testing.assert_allclose(got, np.array(want), rtol=1e-11, atol=1e-13)


@pytest.mark.parametrize("rule", ["fluid", "bulk"])
def test_wall_unknowns_against_a_brute_force_rule(rule):
    """Which particles get a PPE row (eq. 7): fluid off the surface, and wall particles off the
    surface with a fluid neighbour within max(re_n, re_lap) ('fluid') or with one that is itself
    off the surface ('bulk'). A block at the floor and one drop of spray next to the right wall:
    the drop makes wall rows under 'fluid' only. Exact: the same sets by brute force."""
    s = MPSSolver(block_case((0.0, 0.0), (0.1, 0.06), l0=0.01, model__wall_unknowns=rule))
    x = s.x.to_numpy()
    kind = s.parts.kind
    drop = np.nonzero(kind == 0)[0][-1]
    x[drop] = (0.4 - 0.3 * s.l0, 0.2)         # 0.8 l0 from the first wall layer, as spray hits it
    m = _assemble_at(s, x)
    got = set(s.part_of.to_numpy()[:m].tolist())
    surf = s.surf.to_numpy().astype(bool)
    assert surf[drop]
    re = max(s.const.re_n, s.const.re_lap)
    want = set()
    for i in range(s.n):
        if surf[i] or kind[i] == 2:
            continue
        if kind[i] == 0:
            want.add(i)
            continue
        r = np.linalg.norm(x - x[i], axis=1)
        fl = (kind == 0) & (r > 0) & (r < re)
        if rule == "bulk":
            fl &= ~surf
        if fl.any():
            want.add(i)
    assert got == want
    at_drop = {i for i in got if kind[i] == 1 and np.linalg.norm(x[i] - x[drop]) < re}
    assert bool(at_drop) == (rule == "fluid")
    assert any(kind[i] == 1 and x[i][1] < 0 for i in got)           # the floor under the block, both


@pytest.mark.parametrize("form", ["corrected", "corrected_min"])
def test_corrected_gradient_is_exact_for_a_linear_field_on_a_disordered_block(form):
    """model.gradient = 'corrected': M_i^-1 sum (P_j - P_i) r_ij g(r) reproduces a linear field's slope
    exactly in any arrangement (the correction matrix M_i is built from the same pairs). The block is
    a lattice with every particle moved by up to 0.2 l0 at random; 'corrected_min' adds
    (P_i - Pmin_i) C sum r_ij g(r), which vanishes only on the lattice, so it is tested there. Round-off
    only: rtol 1e-9 in f64."""
    case = block_case([0.1, 0.1], [0.3, 0.3], l0=0.01, model__gradient=form)
    s = MPSSolver(case)
    x = s.parts.x.copy()
    fluid = s.parts.kind == 0
    if form == "corrected":
        rng = np.random.default_rng(7)
        x[fluid] += rng.uniform(-0.2, 0.2, size=(fluid.sum(), 2)) * s.l0
        s.x.from_numpy(x)
    slope = np.array([300.0, -700.0])
    phi = 1000.0 + x @ slope
    _, grad = s.operators_of(phi)
    sel = interior(s, 2.4 * s.l0)
    np.testing.assert_allclose(grad[sel], np.broadcast_to(slope, grad[sel].shape), rtol=1e-9)
    if form == "corrected":
        # the paper's (P_j + P_i) form on the same disordered block is far from the slope: the test
        # can tell the two apart
        s2 = MPSSolver(block_case([0.1, 0.1], [0.3, 0.3], l0=0.01))
        s2.x.from_numpy(x)
        _, g2 = s2.operators_of(phi)
        assert np.abs(g2[sel] - slope).max() > 100.0


def test_divergence_relaxation_takes_a_fraction_of_the_divergence_left():
    """model.divergence_relaxation = beta: the PPE's velocity source is div u* - (1 - beta) e, e the
    divergence the last step left (div_left). With u* = u = A x (nothing moved, as surface_at_rest sets
    it) and a known e, div = trace A - (1 - beta) e exactly on the lattice interior (round-off only)."""
    A = np.array([[0.7, 0.2], [-0.3, 0.4]])
    for beta in (1.0, 0.25):
        s = MPSSolver(block_case([0.1, 0.1], [0.3, 0.3], l0=0.01, model__divergence_relaxation=beta))
        x = s.parts.x
        e = np.sin(37.0 * x[:, 0]) * np.cos(23.0 * x[:, 1])
        s.v.from_numpy(x @ A.T)
        s.div_left.from_numpy(e)
        s.surface_at_rest()
        sel = interior(s, 2.2 * s.l0)
        np.testing.assert_allclose(s.div.to_numpy()[sel], np.trace(A) - (1.0 - beta) * e[sel], rtol=1e-9, atol=1e-12)


def test_divergence_left_by_a_step_is_the_divergence_of_the_corrected_velocity():
    """With beta < 1 the corrector stores div u^{n+1} at r^{n+1} (eq. 4's divergence, within re_n, dummies
    included as in n*): compared with a brute-force sum over all particles (round-off only)."""
    s = MPSSolver(block_case([0.1, 0.0], [0.3, 0.1], l0=0.01, model__divergence_relaxation=0.5))
    for _ in range(3):
        s.step()
    x, v, k = s.x.to_numpy(), s.v.to_numpy(), s.kind.to_numpy()
    act = s.active.to_numpy().astype(bool)
    got = s.div_left.to_numpy()
    fl = np.flatnonzero((k == 0) & act)
    re = s.const.re_n
    for i in fl[::7]:
        d = x - x[i]
        r = np.linalg.norm(d, axis=1)
        m = act & (r > 0) & (r < re)
        w = re / (0.85 * r[m] + 0.15 * re) - 1.0
        ref = s.const.c_grad * np.sum(np.einsum("ij,ij->i", v[m] - v[i], d[m]) * w / r[m] ** 2)
        assert abs(got[i] - ref) <= 1e-9 * max(1.0, abs(ref)), (i, got[i], ref)


def test_negative_pressure_zero_leaves_no_tension_and_raises_the_rest():
    """model.negative_pressure = 'zero': a block on the floor, spreading (u = k (x - x_c), k = 2 /s),
    so the PPE asks for tension. With 'clip' the solved pressures go negative; with 'zero' the
    unknowns whose P < 0 are set to 0 and the PPE re-solved. The sign-flipped PPE matrix is an
    M-matrix (positive diagonal, non-positive off-diagonal, inverse >= 0), so with those set to 0
    the others can only rise: every pressure is >= 0 and >= its 'clip' value, up to the CG
    tolerance (1e-10 relative; the bound allows 1e-6 of the largest pressure)."""
    ps = {}
    for mode in ("clip", "zero"):
        case = block_case([0.1, 0.0], [0.3, 0.1], l0=0.01, model__negative_pressure=mode)
        s = MPSSolver(case)
        x = s.parts.x
        v = np.zeros_like(x)
        fl = s.parts.kind == 0
        v[fl, 0] = 2.0 * (x[fl, 0] - 0.2)
        v[fl, 1] = 2.0 * x[fl, 1]
        s.v.from_numpy(v)
        s.step()
        ps[mode] = s.p.to_numpy()
    scale = np.abs(ps["clip"]).max()
    assert ps["clip"].min() < -0.1 * scale          # the scene does ask for tension
    assert ps["zero"].min() >= -1e-6 * scale
    assert np.all(ps["zero"] >= ps["clip"] - 1e-6 * scale)


def test_quasi_compressibility_adds_its_memory_term_to_every_row():
    """model.sound_speed_factor > 0: each sign-flipped row gains (Q - P^n)/((1 + kappa)(c dt)^2), kappa =
    l/(c dt) the bulk viscosity's share (l = model.acoustic_damping H). On the same expanded block the
    rows differ from the incompressible ones by exactly kc on the diagonal and kc P^n on the right
    (P^n the hydrostatic start), kc = 1/((1 + kappa) c^2 dt^2); c = M sqrt(2 g H) with H = 0.2 m."""
    rows = {}
    for factor in (0.0, 10.0):
        # surface 'zero': the lagged surface value follows the start's pressure, which the two differ in
        s = MPSSolver(block_case([0.1, 0.0], [0.3, 0.2], l0=0.01, model__sound_speed_factor=factor,
                                 model__acoustic_damping=0.3, model__surface_pressure="zero"))
        x = s.x.to_numpy()
        fl = s.parts.kind == 0
        x[fl, 0] = 0.2 + (x[fl, 0] - 0.2) * 1.02
        m = _assemble_at(s, x)
        part = s.part_of.to_numpy()[:m]
        rows[factor] = (part, s.pcg.diag.to_numpy()[:m], s.pcg.b.to_numpy()[:m], s.p_th.to_numpy()[part])
    c = 10.0 * np.sqrt(2 * 9.81 * 0.2)
    kap = 0.3 * 0.2 / (c * 1e-4)
    kc = 1.0 / ((1 + kap) * c * c * 1e-8)
    (p0, d0, b0, _), (p1, d1, b1, pn) = rows[0.0], rows[10.0]
    np.testing.assert_array_equal(p0, p1)
    assert pn.max() > 1000.0                              # a hydrostatic memory under 0.2 m of water
    np.testing.assert_allclose(d1 - d0, kc * (1 + 1e-12), rtol=1e-9)
    np.testing.assert_allclose(b1 - b0, kc * pn, rtol=1e-9, atol=1e-9 * np.abs(b0).max())


@pytest.mark.parametrize("precision, rtol", [("f64", 1e-12), ("f32", 1e-5)])
def test_quasi_compressible_step_updates_the_equation_of_state_pressure(precision, rtol):
    """After a step, P^(n+1) = (Q + kappa P^n)/(1 + kappa) for every pressure unknown (Q the solved,
    corrector's pressure) and 0 for every other particle: exact to round-off (f64: 1e-12 relative; f32:
    1e-5, a few ulps of its 6e-8 epsilon through one division, one product and one sum, with margin).
    A particle that is not an unknown keeps its value: 0, or on the free surface its lagged Dirichlet
    value (model.surface_pressure = 'lagged')."""
    s = MPSSolver(block_case([0.1, 0.0], [0.3, 0.2], l0=0.01, model__sound_speed_factor=10.0,
                             model__acoustic_damping=0.3, solver__precision=precision,
                             solver__cg_tol=1e-10 if precision == "f64" else 1e-6))
    pn = s.p_th.to_numpy().copy()
    s.step()
    rows = s.row_of.to_numpy() >= 0
    q, pth = s.p.to_numpy(), s.p_th.to_numpy()
    c = 10.0 * np.sqrt(2 * 9.81 * 0.2)
    kap = 0.3 * 0.2 / (c * s.last["dt"])
    np.testing.assert_allclose(pth[rows], (q[rows] + kap * pn[rows]) / (1 + kap), rtol=rtol,
                               atol=rtol * np.abs(pth).max())
    np.testing.assert_array_equal(pth[~rows], q[~rows])
    assert np.all(q[~rows & (s.surf.to_numpy() != 1)] == 0.0) and q[~rows].max() > 0.0
    assert rows.sum() > 300


def test_relaxed_bulk_stress_follows_its_two_step_recursion():
    """model.bulk_relaxation = m > 0: the bulk viscous stress s = Q - P relaxes over m l/c. With
    kappa = l/(c dt), b = m kappa/(1 + m kappa) and g = 1 + kappa/(1 + m kappa), each step has
    P^(n+1) = P^n + (Q - P^n - b s^n)/g and s^(n+1) = Q - P^(n+1) on every pressure unknown, and
    P = Q, s = 0 elsewhere. Checked over two steps from s^0 = 0 (f64: 1e-10 of the largest P, the
    round-off of a few sums of pressures of 2 kPa)."""
    m = 0.5
    s = MPSSolver(block_case([0.1, 0.0], [0.3, 0.2], l0=0.01, model__sound_speed_factor=10.0,
                             model__acoustic_damping=0.3, model__bulk_relaxation=m, solver__cg_tol=1e-10))
    c = 10.0 * np.sqrt(2 * 9.81 * 0.2)
    pn, sn = s.p_th.to_numpy().copy(), np.zeros(s.n)
    scale = np.abs(pn).max()
    for _ in range(2):
        s.step()
        kap = 0.3 * 0.2 / (c * s.last["dt"])
        b, g = m * kap / (1 + m * kap), 1 + kap / (1 + m * kap)
        rows = s.row_of.to_numpy() >= 0
        q, pth, visc = s.p.to_numpy(), s.p_th.to_numpy(), s.p_visc.to_numpy()
        want = pn + (q - pn - b * sn) / g
        np.testing.assert_allclose(pth[rows], want[rows], rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(visc[rows], (q - want)[rows], rtol=0, atol=1e-10 * scale)
        assert np.all(pth[~rows] == q[~rows]) and np.all(visc[~rows] == 0.0)
        assert rows.sum() > 300
        pn, sn = pth.copy(), visc.copy()
    assert np.abs(sn).max() > 0.0                      # the second step did carry a stress


@pytest.mark.parametrize("precision,rtol", [("f64", 1e-9), ("f32", 2e-3)])
def test_density_memory_off_leaves_the_density_term_out_of_the_equation_of_state(precision, rtol):
    """model.density_memory = false: the same rows and the same solution Q as with memory, but
    P^(n+1) lacks the density term's share rho c^2 gamma_i (dt div u*_i + (n*_i - n0)/n0) of
    (Q - P^n)/(1 + kappa), so P^(n+1) - P^n = -rho c^2 dt div u^(n+1) (docs/pressure.md). Exact up to
    round-off: f64 1e-9 relative to the largest P; f32 2e-3, since the share is a difference of terms
    of rho c^2 = 3.9e5 Pa times O(1e-3) whose f32 rounding is about 3e-8 x 3.9e5 = 0.01 Pa per term."""
    out = {}
    for mem in (True, False):
        s = MPSSolver(block_case([0.1, 0.0], [0.3, 0.2], l0=0.01, model__density_memory=mem,
                                 model__gamma=0.01, model__density_source="full", solver__precision=precision,
                                 solver__cg_tol=1e-10 if precision == "f64" else 1e-6))
        # the same state in both: the block squeezed by 2 % about its centre (n* > n0) and moving
        # with a velocity whose divergence is not zero, so both shares of the density term count
        x = s.x.to_numpy()
        fl = s.parts.kind == 0
        x[fl] = 0.2 + (x[fl] - 0.2) * 0.98
        v = np.zeros_like(x)
        v[fl, 0] = 0.05 * np.sin(20.0 * x[fl, 1])
        v[fl, 1] = -0.02 * (x[fl, 1] - 0.1)
        s.x.from_numpy(x.astype(s.np_real))
        s.v.from_numpy(v.astype(s.np_real))
        dt = 1e-4
        s.neighbours(dt)
        s.predictor(dt, dt)
        s.density_surface()
        s.assemble(dt)
        s.solve_pressure(dt)
        out[mem] = dict(p=s.p.to_numpy(), pth=s.p_th.to_numpy(), div=s.div.to_numpy(), nd=s.nd.to_numpy(),
                        rows=s.row_of.to_numpy() >= 0, dt=dt, n0=s.const.n0, c=s.const.c_sound)
    a, b = out[True], out[False]
    np.testing.assert_array_equal(a["rows"], b["rows"])
    np.testing.assert_array_equal(a["p"], b["p"])           # the rows do not depend on the option
    rows = a["rows"] & (s.parts.kind == 0)                   # fluid rows: gamma = 0.01 (walls: wall_gamma = 0)
    share = 1000.0 * a["c"] ** 2 * 0.01 * (a["dt"] * a["div"] + (a["nd"] - a["n0"]) / a["n0"])
    scale = np.abs(a["pth"]).max()
    assert np.abs(share[rows]).max() > 1e-3 * scale          # the test can see the difference
    np.testing.assert_allclose(a["pth"][rows] - b["pth"][rows], share[rows], rtol=0, atol=rtol * scale)
    walls = a["rows"] & (s.parts.kind != 0)
    np.testing.assert_allclose(a["pth"][walls], b["pth"][walls], rtol=0, atol=rtol * scale)


def test_hydrostatic_start_is_rho_g_depth():
    """The quasi-compressible start: P = rho g (top - y) for each fluid particle, top its block's surface,
    and for a wall particle within max(re_n, re_lap) of a block; exact values (two blocks, tops 0.2 and
    0.1 m)."""
    from taichi_mps.case import case_from_dict
    from taichi_mps.core.geometry import build_particles, hydrostatic_pressure
    case = case_from_dict({"domain": {"dim": 2, "l0": 0.01},
                           "water": [{"min": [0.0, 0.0], "max": [0.1, 0.2]},
                                     {"min": [0.25, 0.0], "max": [0.4, 0.1]}]})
    parts = build_particles(case)
    p = hydrostatic_pressure(case, parts.x, parts.kind)
    x, fl = parts.x, parts.kind == 0
    top = np.where(x[:, 0] < 0.2, 0.2, 0.1)
    np.testing.assert_allclose(p[fl], 1000 * 9.81 * (top[fl] - x[fl, 1]), rtol=1e-12)
    floor_under_1 = (parts.kind == 1) & (x[:, 0] > 0.0) & (x[:, 0] < 0.1) & (x[:, 1] < 0)
    np.testing.assert_allclose(p[floor_under_1], 1000 * 9.81 * (0.2 - x[floor_under_1, 1]), rtol=1e-12)
    gap = (parts.kind == 1) & (x[:, 0] > 0.13) & (x[:, 0] < 0.22)     # more than 2.1 l0 from both blocks
    assert gap.any() and np.all(p[gap] == 0.0)


@pytest.mark.parametrize("weight", [1.0, 2.0])
def test_space_potential_particle_solves_the_surface_against_a_zero_pressure_neighbour(weight):
    """model.free_surface = 'spp': a fluid particle flagged as surface is a PPE unknown (not P = 0), and a fluid
    row with n* < n0 gains c_lap w (n0 - n*) on its diagonal (its space potential particle, at P = 0, of
    w = model.spp_weight times the deficit) while its density term drops the deficit. Checked row by row against the 'flag' assembly of the same block: the
    rows common to both have the same off-diagonal sums, and the diagonal differs by exactly that weight
    (plus the surface neighbours' own weights where those became unknowns, which stay on the diagonal)."""
    rows = {}
    for mode in ("flag", "spp"):
        s = MPSSolver(block_case([0.1, 0.0], [0.3, 0.1], l0=0.01, model__free_surface=mode,
                                 model__sound_speed_factor=0.0, model__spp_weight=weight))
        x = s.x.to_numpy()
        m = _assemble_at(s, x)
        part = s.part_of.to_numpy()[:m]
        rows[mode] = (s, m, dict(zip(part.tolist(), range(m))))
    s_f, m_f, r_f = rows["flag"]
    s_s, m_s, r_s = rows["spp"]
    surf = s_f.surf.to_numpy().astype(bool)
    fl = s_f.parts.kind == 0
    assert (surf & fl).sum() > 20
    assert all(i in r_s for i in np.nonzero(surf & fl)[0])          # surface fluid: unknowns with spp
    assert not any(i in r_f for i in np.nonzero(surf & fl)[0])      # and P = 0 rows without
    nd = s_s.nd.to_numpy()
    diag_f, diag_s = s_f.pcg.diag.to_numpy(), s_s.pcg.diag.to_numpy()
    for i in np.nonzero(fl & ~surf)[0][::7]:
        extra = s_s.const.c_lap * weight * max(s_s.const.n0 - nd[i], 0.0)
        np.testing.assert_allclose(diag_s[r_s[i]], diag_f[r_f[i]] + extra * (1 + 1e-12), rtol=1e-12)


@pytest.mark.parametrize("stage", ["corrector", "predictor"])
def test_collision_exchanges_the_approach_with_its_restitution_at_either_stage(stage):
    """Two fluid particles 0.4 l0 apart closing at 1 m/s, no gravity or viscosity: the collision leaves
    them separating at e x 1 m/s (e = 0.2), u1 = -0.1, u2 = +0.1 m/s, exactly. At the 'predictor' stage
    it acts on u* before the PPE, so the divergence the PPE sees is that of the separating pair (> 0);
    at the 'corrector' stage the PPE sees the approach (< 0). Both are isolated (surface, P = 0)."""
    from taichi_mps.core.geometry import Particles
    from taichi_mps.core.kinds import FLUID
    l0 = 0.01
    case = block_case([0.1, 0.1], [0.12, 0.11], l0=l0, fluid__gravity=0.0, fluid__nu=0.0,
                      model__artificial_viscosity=0.0, model__collision_stage=stage)
    x = np.array([[0.2, 0.2], [0.2 + 0.4 * l0, 0.2]])
    s = MPSSolver(case, Particles(x=x, kind=np.full(2, FLUID), is_dam=np.zeros(2, bool)))
    s.v.from_numpy(np.array([[0.5, 0.0], [-0.5, 0.0]], dtype=s.np_real))
    s.step()
    v = s.v.to_numpy()
    assert v[:, 0] == pytest.approx([-0.1, 0.1], abs=1e-12)
    assert v[:, 1] == pytest.approx([0.0, 0.0], abs=1e-12)
    assert (s.p.to_numpy() == 0.0).all()
    div = s.div.to_numpy()
    assert (div > 0).all() if stage == "predictor" else (div < 0).all()


@pytest.mark.parametrize("rule", ["full", "normal", "fluid", "slip"])
def test_wall_divergence_against_a_brute_force_sum(rule):
    """model.wall_divergence: div u* (eq. 4) of a block on the floor, shifted 0.3 l0 off the wall
    lattice, with random velocities on every particle, in the rows of fluid and of wall particles,
    against a brute-force sum over all particles. A pair with a wall particle keeps ((u_j - u_i).n) n,
    n the wall's inward normal (+y on the floor, +x / -x on the side walls, the diagonal at a corner;
    j's if j is wall, else i's), for 'normal' in every row and for 'fluid' in the fluid rows only;
    'full' keeps all of u_j - u_i (round-off only). 'slip' keeps the normal rule in the fluid rows and
    for wall-wall and wall-dummy pairs, and in a wall row takes u_j - u_i - s_i for a fluid j, s_i the
    tangential part of the W-weighted mean u of i's fluid neighbours within re_n."""
    from taichi_mps.core.geometry import wall_normals
    s = MPSSolver(block_case([0.0, 0.0], [0.1, 0.05], l0=0.01, model__wall_divergence=rule))
    x = s.parts.x.astype(float).copy()
    k = s.parts.kind
    fl = k == 0
    x[fl, 0] += 0.3 * s.l0
    rng = np.random.default_rng(5)
    v = rng.normal(size=x.shape)
    s.x.from_numpy(x)
    s.v.from_numpy(v)
    s.surface_at_rest()
    got = s.div.to_numpy()
    nrm = wall_normals(s.case, s.parts)
    wall = k == 1
    floor = wall & (x[:, 1] < 0) & (x[:, 0] > 0)
    assert np.allclose(nrm[floor & (x[:, 0] < 0.4)], [0.0, 1.0])
    re = s.const.re_n
    near_water = wall & (x[:, 0] < 0.12) & (x[:, 1] < 0.07)
    rows = np.concatenate([np.flatnonzero(fl)[::3], np.flatnonzero(near_water)])
    assert near_water.sum() > 10
    for i in rows:
        d = x - x[i]
        r = np.linalg.norm(d, axis=1)
        m = (r > 0) & (r < re)
        du = v[m] - v[i]
        if rule == "slip" and wall[i]:
            f = m & fl
            wf = re / (0.85 * r[f] + 0.15 * re) - 1.0
            ub = (wf[:, None] * v[f]).sum(0) / wf.sum()
            slip = ub - ub.dot(nrm[i]) * nrm[i]
            n = np.where(wall[m][:, None], nrm[m], nrm[i])
            normal = np.einsum("ij,ij->i", du, n)[:, None] * n
            du = np.where(fl[m][:, None], du - slip, normal)
        elif rule != "full":
            n = np.where(wall[m][:, None], nrm[m], nrm[i])           # j's normal, else i's
            pair = wall[m] | wall[i] if rule in ("normal", "slip") else wall[m] & fl[i]
            du = np.where(pair[:, None], np.einsum("ij,ij->i", du, n)[:, None] * n, du)
        w = re / (0.85 * r[m] + 0.15 * re) - 1.0
        ref = s.const.c_grad * np.sum(np.einsum("ij,ij->i", du, d[m]) * w / r[m] ** 2)
        assert abs(got[i] - ref) <= 1e-9 * max(1.0, abs(ref)), (i, got[i], ref)


def test_normal_wall_divergence_reads_no_compression_from_water_sliding_along_the_floor():
    """A block moving as one along the floor (u = (U, 0), walls at rest), off the wall lattice by
    0.3 l0: with 'normal' every fluid particle's div u* is 0 (round-off); with 'full' the bottom row
    reads the wall lattice's spacing as a divergence (1.42 % of U / l0 at this offset, 1.59 % at 0.2 l0,
    0 at 0.5 l0 where the row sits symmetrically; the bar is a third of it)."""
    out = {}
    for rule in ("full", "normal"):
        s = MPSSolver(block_case([0.1, 0.0], [0.3, 0.05], l0=0.01, model__wall_divergence=rule))
        x = s.parts.x.astype(float).copy()
        fl = s.parts.kind == 0
        x[fl, 0] += 0.3 * s.l0
        v = np.zeros_like(x)
        v[fl, 0] = 1.0
        s.x.from_numpy(x)
        s.v.from_numpy(v)
        s.surface_at_rest()
        out[rule] = np.abs(s.div.to_numpy()[fl & (x[:, 1] < s.l0)]).max()
    assert out["normal"] < 1e-9
    assert out["full"] > 0.005 * 1.0 / 0.01


def test_slip_wall_rows_read_stretching_along_the_wall_but_not_sliding():
    """model.wall_divergence = 'slip' in the floor's wall rows, on a lattice block (exact sums):
    - sliding, u = (U, 0): the wall rows read no divergence (round-off), as with 'normal'; 'full'
      reads the uniform slip against the one-sided fluid neighbourhood once the block is off the
      lattice by 0.3 l0 (checked there);
    - a divergence-free stagnation flow onto the floor, u = a (x - x0, -y): 'normal' keeps only the
      normal approach and reads a compression; 'slip' also reads the water spreading along the wall,
      as 'full' does (equal to round-off on the lattice, where the fluid neighbours sit symmetrically
      along the wall, so the slip term sums to zero), and its reading is under half of 'normal's
      (0.098 a against 0.254 a at this spacing)."""
    def wall_rows(rule, flow, shift):
        s = MPSSolver(block_case([0.1, 0.0], [0.3, 0.05], l0=0.01, model__wall_divergence=rule))
        x = s.parts.x.astype(float).copy()
        k = s.parts.kind
        fl, wall = k == 0, k == 1
        x[fl, 0] += shift * s.l0
        v = np.zeros_like(x)
        if flow == "slide":
            v[fl, 0] = 1.0
        else:
            v[fl, 0] = x[fl, 0] - 0.2
            v[fl, 1] = -x[fl, 1]
        s.x.from_numpy(x)
        s.v.from_numpy(v)
        s.surface_at_rest()
        rows = wall & (x[:, 1] < 0) & (x[:, 1] > -s.l0) & (np.abs(x[:, 0] - 0.2) < 0.05)
        assert rows.sum() >= 9
        return s.div.to_numpy()[rows]
    assert np.abs(wall_rows("slip", "slide", 0.3)).max() < 1e-9
    assert np.abs(wall_rows("full", "slide", 0.3)).max() > 1e-2
    full, slip, normal = (wall_rows(r, "stagnation", 0.0) for r in ("full", "slip", "normal"))
    assert np.allclose(slip, full, atol=1e-9)
    assert (normal < 0).all() and (np.abs(slip) < 0.5 * np.abs(normal)).all()


@pytest.mark.parametrize("precision, rtol", [("f64", 1e-10), ("f32", 1e-4)])
def test_neumann_wall_rows_carry_the_hydrostatic_pressure_through_the_wall(precision, rtol):
    """model.wall_pressure = 'neumann': a wall row is sum w_ij (P_i - P_j) = rho sum w_ij g.(r_i - r_j), the
    discrete dP/dn = rho g.n of a wall at rest. So the hydrostatic field rho g (top - y), top the top layer's
    height, satisfies exactly every wall row more than re_lap below the top (floor, side walls and the
    bottom corners; nearer the top a row also reaches the surface-flagged wall particles above the water,
    which are P = 0), and the fluid rows are those of the default assembly. Tolerances, relative to the
    largest |diag P| of a row: sums of ~30 terms round at ~30 epsilon, 7e-15 in f64 and 2e-6 in f32, so
    1e-10 and 1e-4 leave a wide margin and still catch a wrong weight or sign (an error of one term is
    ~1e-2)."""
    rows = {}
    for rule in ("divergence", "neumann"):
        # surface 'zero': the fluid rows are then bit-identical; the lagged surface values (the default)
        # read the wall particles' start pressures, which differ between the two rules in the last bit
        s = MPSSolver(block_case([0.0, 0.0], [0.4, 0.2], l0=0.01, model__wall_pressure=rule,
                                 model__surface_pressure="zero", solver__precision=precision,
                                 solver__cg_tol=1e-10 if precision == "f64" else 1e-6))
        m = _assemble_at(s, s.x.to_numpy())
        part = s.part_of.to_numpy()[:m]
        rows[rule] = (s, m, part)
    s, m, part = rows["neumann"]
    x, kind = s.x.to_numpy(), s.kind.to_numpy()
    top = x[kind == 0, 1].max()
    p = 1000.0 * 9.81 * (top - x[part, 1])
    diag, b = s.pcg.diag.to_numpy()[:m], s.pcg.b.to_numpy()[:m]
    beg, nlo, ubeg, uend = (f.to_numpy()[:m] for f in (s.pcg.beg, s.pcg.nlo, s.pcg.ubeg, s.pcg.uend))
    col, val = s.pcg.col.to_numpy(), s.pcg.val.to_numpy()
    wall = kind[part] == 1
    deep = wall & (x[part, 1] < top - 0.025)
    assert deep.sum() > 60 and (x[part[deep], 0] < 0).any() and (x[part[deep], 0] > 0.4).any()
    scale = np.abs(diag * p).max()
    for r in np.flatnonzero(deep):
        ks = np.r_[beg[r]:beg[r] + nlo[r], ubeg[r]:uend[r]]
        ap = diag[r] * p[r] + (val[ks] * p[col[ks]]).sum()
        assert abs(ap - b[r]) <= rtol * scale, (r, ap, b[r])
    s0, m0, part0 = rows["divergence"]
    np.testing.assert_array_equal(part0, part)
    fl = ~wall
    np.testing.assert_array_equal(s0.pcg.diag.to_numpy()[:m][fl], diag[fl])
    np.testing.assert_array_equal(s0.pcg.b.to_numpy()[:m][fl], b[fl])

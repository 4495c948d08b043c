"""Tests for the headless 3D sphere renderer with a z-buffer (taichi_mps.render.frames3d)."""
import os

import matplotlib
import numpy as np
import pytest

from taichi_mps.core.kinds import DUMMY, FLUID, WALL
from taichi_mps.render.frames3d import Renderer3D

WHITE = np.array([255, 255, 255], dtype=np.uint8)


@pytest.fixture(scope="module")
def side():
    # 1000 px per metre: radius 0.01 m -> 10 px spheres; plot area 400 x 200 px
    return Renderer3D((0.0, 0.0, 0.0), (0.4, 0.2, 0.1), "side", -500.0, 3000.0, "Pa", 0.01,
                      200, width_px=400)


@pytest.fixture(scope="module")
def persp():
    return Renderer3D((0.0, 0.0, 0.0), (0.4, 0.4, 0.1), "perspective", 0.0, 1.0, "m/s", 0.01,
                      200, width_px=400, cull_walls=False)


def arrays(x, kind=FLUID, value=0.0):
    """(x, kind, value, active) for particles at positions x, all active."""
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    n = len(x)
    return (x, np.broadcast_to(np.asarray(kind), (n,)).copy(),
            np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)).copy(), np.ones(n, bool))


def plot(r, img):
    return img[:r.plot_height]


def drawn(r, img):
    return np.any(plot(r, img) != 255, axis=-1)


def pixel_centre_point(r, row, col, z):
    """World point of the side renderer whose projection is the centre of pixel (row, col)."""
    s = r.px_per_unit
    return (r.box_min[0] + (col + 0.5) / s, r.box_max[1] - (row + 0.5) / s, z)


def cmap_rgb(v, vmin, vmax, name="viridis"):
    norm = matplotlib.colors.Normalize(vmin=vmin, vmax=vmax, clip=True)
    return np.array(matplotlib.colormaps[name](norm(v), bytes=True)[:3], dtype=float)


def convex_hull_area(pts):
    """Area of the convex hull of 2D points (monotone chain + shoelace)."""
    pts = sorted(set(map(tuple, np.round(pts, 9))))

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    hull = np.array(lower[:-1] + upper[:-1])
    x, y = hull[:, 0], hull[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


# ---------------------------------------------------------------------------- layout
def test_shape_layout_and_band(side, persp):
    img = side.render(*arrays([0.2, 0.1, 0.05]), t=0.0)
    assert img.dtype == np.uint8 and img.shape == (side.height, 400, 3)
    assert side.plot_height == 200 and side.height == side.plot_height + side.band_height
    assert side.max_label == "3000 Pa" and side.min_label == "-500"
    band = img[side.plot_height:]
    colours = {tuple(c) for c in band.reshape(-1, 3)}
    assert tuple(side.lut[0]) in colours and tuple(side.lut[-1]) in colours
    assert (0, 0, 0) in colours  # text ink
    assert persp.max_label == "1 m/s"
    # the perspective plot area follows the projected box's aspect
    img = persp.render(*arrays(np.zeros((0, 3))), t=0.0)
    assert img.shape == (persp.height, 400, 3) and 100 < persp.plot_height < 1600
    assert not drawn(persp, img).any()


def test_time_stamp_only_in_band(side):
    args = arrays([0.2, 0.1, 0.05])
    a, b = side.render(*args, t=0.140), side.render(*args, t=0.150)
    diff = np.any(a != b, axis=-1)
    assert diff.sum() > 0 and not diff[:side.plot_height].any()
    assert a.tobytes() == side.render(*args, t=0.140).tobytes()


def test_side_view_orientation(side):
    h, w = side.plot_height, side.width
    hi = drawn(side, side.render(*arrays([0.1, 0.17, 0.05]), t=0.0))
    assert hi[: h // 2].any() and not hi[h // 2:].any()  # y up
    right = drawn(side, side.render(*arrays([0.35, 0.1, 0.05]), t=0.0))
    assert right[:, w // 2:].any() and not right[:, : w // 2].any()  # x right
    row, col = side.world_to_pixel((0.1005, 0.0505, 0.07))
    assert (row, col) == (149, 100)  # 1000 px/m, rows counted down from y = 0.2


def test_side_view_extent_is_the_box_in_metres(side):
    # the side view of the 0.4 x 0.2 m box at 1000 px/m: the plot area is exactly the box's x-y face
    assert side.extent == pytest.approx((0.0, 0.4, 0.0, 0.2), abs=1e-12)


def test_default_camera_front_right_above():
    r = Renderer3D((0.0, 0.0, 0.0), (0.4, 0.4, 0.1), "perspective", 0.0, 1.0, "Pa", 0.002, 10)
    cx, cy, cz = r.camera_position
    assert cx > 0.4 and cy > 0.4 and cz > 0.1
    # the whole box is in the picture: its corners project inside the plot area
    for x in (0.0, 0.4):
        for y in (0.0, 0.4):
            for z in (0.0, 0.1):
                row, col = r.world_to_pixel((x, y, z))
                assert 0 <= row <= r.plot_height and 0 <= col <= r.width


# ---------------------------------------------------------------------------- z-buffer
@pytest.mark.parametrize("flip", [False, True])
def test_near_sphere_wins_overlap_in_any_order(side, flip):
    a, b = [0.20, 0.1, 0.03], [0.21, 0.1, 0.06]  # b is nearer (larger z)
    x = np.array([a, b])
    kind = np.array([WALL, FLUID])
    if flip:
        x, kind = x[::-1], kind[::-1]
    img = side.render(x, kind, [1000.0, 1000.0], None, 0.0)
    ov = side.world_to_pixel((0.205, 0.1, 0.0))  # covered by both discs
    near_i = 0 if kind[0] == FLUID else 1
    assert side.index_image()[ov] == near_i
    alone = side.render(x[near_i:near_i + 1], kind[near_i:near_i + 1], [1000.0], None, 0.0)
    np.testing.assert_array_equal(img[ov], alone[ov])
    # swap the depths: the wall is now nearer and wins
    x2 = x.copy()
    x2[:, 2] = x[::-1, 2]
    img2 = side.render(x2, kind, [1000.0, 1000.0], None, 0.0)
    assert side.index_image()[ov] == 1 - near_i
    assert not np.array_equal(img2[ov], img[ov])


def test_per_pixel_depth_not_painters_order():
    # intersecting spheres, radius 50 px: B's centre is nearer and B's disc covers A's
    # centre, yet A's surface is nearer there, so A shows at its centre (a painter's
    # algorithm by centre depth would draw B over it)
    r = 0.05
    big = Renderer3D((0.0, 0.0, 0.0), (0.4, 0.2, 0.1), "side", 0.0, 1.0, "", r, 2,
                     width_px=400)
    a = np.array([0.2, 0.1, 0.0])
    b = a + [0.9 * r, 0.0, 0.3 * r]
    for x in (np.array([a, b]), np.array([b, a])):
        ia = int(np.flatnonzero(x[:, 0] == a[0])[0])
        big.render(x, [FLUID, WALL] if ia == 0 else [WALL, FLUID], [0.0, 0.0], None, 0)
        idx = big.index_image()
        assert idx[big.world_to_pixel(a)] == ia          # A's own front at its centre
        assert idx[big.world_to_pixel(b)] == 1 - ia      # B's own front at its centre
        # along the row through both centres the winner switches at the intersection
        # curve: where sqrt(1 - u^2) = 0.3 + sqrt(1 - (u - 0.9)^2), u = offset from A / r
        u = np.linspace(0.0, 0.9, 90001)
        gap = np.sqrt(1 - u ** 2) - 0.3 - np.sqrt(1 - (u - 0.9) ** 2)
        u_star = u[np.argmin(np.abs(gap))]
        assert 0.1 < u_star < 0.3
        row, ca = big.world_to_pixel(a)
        switch = ca + int(np.argmax(idx[row, ca:] != ia))   # first column showing B
        expect = (a[0] + u_star * r - big.box_min[0]) * big.px_per_unit
        assert abs(switch + 0.5 - expect) <= 1.0


def test_perspective_nearer_sphere_covers_its_farther_copy(persp):
    cam = np.array(persp.camera_position)
    fwd = np.array(persp.camera_forward)
    centre = 0.5 * (np.array(persp.box_min) + np.array(persp.box_max))
    d = np.dot(centre - cam, fwd)
    near, far = cam + 0.9 * d * fwd, cam + 1.1 * d * fwd  # both on the optical axis
    for x in (np.array([near, far]), np.array([far, near])):
        persp.render(*arrays(x), t=0.0)
        inear = int(np.flatnonzero(np.all(x == near, axis=1))[0])
        assert persp.index_image()[persp.world_to_pixel(near)] == inear


# ---------------------------------------------------------------------------- size
def test_perspective_farther_sphere_is_smaller(persp):
    cam = np.array(persp.camera_position)
    fwd = np.array(persp.camera_forward)
    centre = 0.5 * (np.array(persp.box_min) + np.array(persp.box_max))
    d = np.dot(centre - cam, fwd)
    counts = []
    for f in (0.8, 1.0, 1.2):
        img = persp.render(*arrays(cam + f * d * fwd), t=0.0)
        counts.append(int(drawn(persp, img).sum()))
    assert counts[0] > counts[1] > counts[2] > 0
    # area ~ 1 / distance^2 (within 15 %)
    assert counts[0] / counts[2] == pytest.approx((1.2 / 0.8) ** 2, rel=0.15)


def test_side_view_size_independent_of_depth(side):
    masks = [drawn(side, side.render(*arrays([0.2, 0.1, z]), t=0.0)) for z in (0.0, 0.05, 0.1)]
    for m in masks[1:]:
        np.testing.assert_array_equal(m, masks[0])
    R = side.particle_radius * side.px_per_unit
    assert abs(masks[0].sum() - np.pi * R * R) < 0.1 * np.pi * R * R


def test_tiny_sphere_still_covers_its_pixel():
    r = Renderer3D((0.0, 0.0, 0.0), (1.0, 1.0, 1.0), "perspective", 0.0, 1.0, "", 1e-6, 4,
                   width_px=100)
    img = r.render(*arrays([0.5, 0.5, 0.5], kind=WALL), t=0.0)
    d = drawn(r, img)
    assert d.sum() == 1 and d[r.world_to_pixel((0.5, 0.5, 0.5))]


# ---------------------------------------------------------------------------- shading / colour
def test_lambert_shading_lit_side_brighter_than_rim(side):
    row, col = 100, 200
    p = pixel_centre_point(side, row, col, 0.05)
    img = plot(side, side.render(*arrays(p, kind=WALL), t=0.0)).astype(int)
    R = side.particle_radius * side.px_per_unit
    lx, ly, _ = side.LIGHT_DIR
    n = np.hypot(lx, ly)
    toward = (row - int(round(0.6 * R * ly / n)), col + int(round(0.6 * R * lx / n)))
    rim = (row + int(round(0.9 * R * ly / n)), col - int(round(0.9 * R * lx / n)))
    lit, centre, dark = img[toward].sum(), img[row, col].sum(), img[rim].sum()
    assert lit > centre > dark
    # the rim facing away gets the ambient term only
    np.testing.assert_allclose(img[rim], np.array(Renderer3D.WALL_RGB) * side.AMBIENT, atol=1.5)
    # grey stays grey when shaded
    assert img[toward][0] == img[toward][1] == img[toward][2]


@pytest.mark.parametrize("v", [-500.0, 3000.0, 1250.0, -1e9, 1e9])
def test_fluid_centre_colour_is_colormap_times_centre_shade(side, v):
    # the centre pixel sees the normal (0, 0, 1): colour = colormap(v) * CENTRE_SHADE (+-1)
    row, col = 120, 150
    p = pixel_centre_point(side, row, col, 0.05)
    img = side.render(*arrays(p, value=v), t=0.0)
    want = cmap_rgb(v, -500.0, 3000.0) * side.CENTRE_SHADE
    np.testing.assert_allclose(img[row, col].astype(float), want, atol=1.0)
    assert 0.8 < side.CENTRE_SHADE < 1.0


def test_scale_ends_differ_and_walls_dam_colours(side):
    row, col = 120, 150
    p = pixel_centre_point(side, row, col, 0.05)
    lo = side.render(*arrays(p, value=-500.0), t=0.0)[row, col]
    hi = side.render(*arrays(p, value=3000.0), t=0.0)[row, col]
    assert np.abs(lo.astype(int) - hi.astype(int)).sum() > 100
    x, _, v, act = arrays(p)
    wall = side.render(x, [WALL], v, act, 0.0)[row, col].astype(float)
    dam = side.render(x, [WALL], v, act, 0.0, is_dam=[True])[row, col].astype(float)
    np.testing.assert_allclose(wall, np.array(Renderer3D.WALL_RGB) * side.CENTRE_SHADE, atol=1)
    np.testing.assert_allclose(dam, np.array(Renderer3D.DAM_RGB) * side.CENTRE_SHADE, atol=1)
    assert wall[0] == wall[1] == wall[2] > 150      # light grey
    assert dam[0] > dam[1] > dam[2]                   # orange-brown


def test_other_colormap():
    r = Renderer3D((0.0, 0.0, 0.0), (0.4, 0.2, 0.1), "side", 0.0, 1.0, "", 0.01, 4,
                   width_px=400, colormap="plasma")
    p = pixel_centre_point(r, 100, 200, 0.05)
    img = r.render(*arrays(p, value=0.7), t=0.0)
    np.testing.assert_allclose(img[100, 200].astype(float),
                               cmap_rgb(0.7, 0.0, 1.0, "plasma") * r.CENTRE_SHADE, atol=1)


# ---------------------------------------------------------------------------- what is drawn
def test_dummy_inactive_nan_never_drawn(side):
    p = [0.2, 0.1, 0.05]
    for kind, dam in ((DUMMY, None), (DUMMY, [True])):
        img = side.render(*arrays(p, kind=kind), t=0.0, is_dam=dam)
        assert not drawn(side, img).any()
    x, k, v, _ = arrays(p)
    assert not drawn(side, side.render(x, k, v, [False], 0.0)).any()
    bad = np.array([[np.nan, 0.1, 0.05], [0.2, np.inf, 0.05], [0.2, 0.1, np.nan],
                    [5.0, 0.1, 0.05], [0.2, -3.0, 0.05]])
    img = side.render(*arrays(bad), t=0.0)
    assert not drawn(side, img).any()
    # one good particle among NaNs is drawn, and index_image points at it
    x = np.vstack([bad, [p]])
    side.render(*arrays(x), t=0.0)
    assert side.index_image()[side.world_to_pixel(p)] == len(bad)
    assert set(np.unique(side.index_image())) == {-1, len(bad)}


def test_show_selects_categories(side):
    x = np.array([[0.1, 0.1, 0.05], [0.3, 0.1, 0.05], [0.2, 0.1, 0.05]])
    kind = [FLUID, WALL, WALL]
    dam = [False, False, True]
    v = [0.0, 0.0, 0.0]
    pix = [side.world_to_pixel(p) for p in x]

    def visible(show):
        side.render(x, kind, v, None, 0.0, is_dam=dam, show=show)
        idx = side.index_image()
        return [idx[q] >= 0 for q in pix]

    assert visible(("fluid", "wall")) == [True, True, True]
    assert visible(("fluid",)) == [True, False, False]
    assert visible(("wall",)) == [False, True, True]
    assert visible("fluid") == [True, False, False]
    assert visible(()) == [False, False, False]


def test_wall_culling_side_view():
    kw = dict(tank_min=(0.0, 0.0, 0.0), tank_max=(0.4, 0.4, 0.1))
    box = ((-0.02, -0.02, -0.02), (0.42, 0.42, 0.12))
    on = Renderer3D(*box, "side", 0.0, 1.0, "Pa", 0.002, 10, width_px=200, **kw)
    off = Renderer3D(*box, "side", 0.0, 1.0, "Pa", 0.002, 10, width_px=200, cull_walls=False,
                     **kw)
    # front wall (z > 0.1), back wall (z < 0), left wall (x < 0), fluid in front of the tank
    x = np.array([[0.1, 0.2, 0.102], [0.3, 0.2, -0.002], [-0.002, 0.2, 0.05],
                  [0.2, 0.3, 0.11]])
    kind = [WALL, WALL, WALL, FLUID]
    dam = [False, False, False, False]
    for r, want in ((on, [False, True, True, True]), (off, [True, True, True, True])):
        r.render(x, kind, np.zeros(4), None, 0.0, is_dam=dam)
        idx = r.index_image()
        assert [idx[r.world_to_pixel(p)] == i for i, p in enumerate(x)] == want


def test_wall_culling_perspective_default_camera():
    r = Renderer3D((-0.02, -0.02, -0.02), (0.42, 0.42, 0.12), "perspective", 0.0, 1.0, "Pa",
                   0.004, 10, width_px=300, tank_min=(0, 0, 0), tank_max=(0.4, 0.4, 0.1))
    # camera is front-right-above: front (z > 0.1) and right (x > 0.4) walls are culled;
    # back (z < 0), left (x < 0) and floor (y < 0) walls are kept
    x = np.array([[0.2, 0.2, 0.102], [0.402, 0.2, 0.05], [0.2, 0.2, -0.002],
                  [-0.002, 0.2, 0.05], [0.2, -0.002, 0.05], [0.2, -0.002, 0.102]])
    r.render(x, np.full(len(x), WALL), np.zeros(len(x)), None, 0.0)
    idx = r.index_image()
    seen = [idx[r.world_to_pixel(p)] == i for i, p in enumerate(x)]
    assert seen == [False, False, True, True, True, False]


# ---------------------------------------------------------------------------- determinism
@pytest.mark.parametrize("view", ["perspective", "side"])
def test_order_independence(view):
    rng = np.random.default_rng(1)
    n = 4000
    r = Renderer3D((0.0, 0.0, 0.0), (0.4, 0.4, 0.1), view, 0.0, 3000.0, "Pa", 0.004, n,
                   width_px=300, cull_walls=False)
    x = rng.uniform((0, 0, 0), (0.4, 0.4, 0.1), (n, 3))
    x[:200] = np.round(x[:200] / 0.004) * 0.004       # lattice points: exact depth ties
    x[200:300] = x[300:400]                           # coincident pairs with other kinds
    kind = rng.integers(0, 3, n)
    dam = rng.random(n) < 0.05
    v = rng.uniform(-500, 3500, n)
    act = rng.random(n) < 0.95
    a = r.render(x, kind, v, act, 0.25, is_dam=dam)
    ia = r.index_image()
    perm = rng.permutation(n)
    b = r.render(x[perm], kind[perm], v[perm], act[perm], 0.25, is_dam=dam[perm])
    assert a.tobytes() == b.tobytes()
    ib = r.index_image()
    hit = ib >= 0
    np.testing.assert_array_equal(hit, ia >= 0)
    # same visible particle, up to exact duplicates
    np.testing.assert_array_equal(x[perm[ib[hit]]], x[ia[hit]])
    # repeated renders identical, and nothing leaks from a different frame in between
    r.render(x[:10] + 0.01, kind[:10], v[:10], act[:10], 9.0)
    assert r.render(x, kind, v, act, 0.25, is_dam=dam).tobytes() == a.tobytes()


# ---------------------------------------------------------------------------- errors
def test_constructor_errors():
    ok = dict(box_min=(0, 0, 0), box_max=(0.4, 0.4, 0.1), view="side", vmin=0.0, vmax=1.0,
              label="Pa", particle_radius=0.002, max_particles=10)
    Renderer3D(**ok)
    cases = [
        (dict(box_max=(0.4, 0.0, 0.1)), "box_max"),
        (dict(box_min=(0, 0)), "box_min"),
        (dict(box_min=(0, np.nan, 0)), "box_min"),
        (dict(view="top"), "view"),
        (dict(vmin=1.0, vmax=1.0), "vmax > vmin"),
        (dict(vmax=np.inf), "vmax"),
        (dict(label=3), "label"),
        (dict(particle_radius=0.0), "particle_radius"),
        (dict(max_particles=0), "max_particles"),
        (dict(width_px=10), "width_px"),
        (dict(colormap="no-such-map"), "colormap"),
        (dict(view="perspective", elevation_deg=90.0), "elevation_deg"),
        (dict(view="perspective", fov_deg=0.0), "fov_deg"),
        (dict(view="perspective", distance_factor=-1.0), "distance_factor"),
        (dict(view="perspective", distance_factor=0.1), "bounding sphere"),
        (dict(tank_min=(0, 0, 0), tank_max=(-1, 0.4, 0.1)), "tank_max"),
        (dict(box_max=(0.01, 0.4, 0.1)), "too tall"),
    ]
    for bad, msg in cases:
        with pytest.raises(ValueError, match=msg):
            Renderer3D(**{**ok, **bad})


def test_render_errors(side):
    n = 3
    good = arrays(np.full((n, 3), 0.05))
    with pytest.raises(ValueError, match="shape"):
        side.render(np.zeros((n, 2)), *good[1:], t=0.0)
    with pytest.raises(ValueError, match="max_particles"):
        side.render(*arrays(np.zeros((201, 3))), t=0.0)
    with pytest.raises(ValueError, match="value has 2"):
        side.render(good[0], good[1], np.zeros(2), good[3], 0.0)
    with pytest.raises(ValueError, match="kind"):
        side.render(good[0], [0, 1, 7], good[2], good[3], 0.0)
    with pytest.raises(ValueError, match="show"):
        side.render(*good, t=0.0, show=("fluid", "dummy"))
    with pytest.raises(ValueError, match="is_dam"):
        side.render(*good, t=0.0, is_dam=[True])
    with pytest.raises(ValueError, match="t must"):
        side.render(*good, t=np.nan)
    # exactly max_particles is fine
    assert side.render(*arrays(np.full((200, 3), 0.05)), t=0.0).shape == (side.height, 400, 3)


# ---------------------------------------------------------------------------- IO
def test_save_png_roundtrip_atomic(tmp_path, side):
    from PIL import Image

    args = arrays([[0.1, 0.1, 0.05], [0.3, 0.05, 0.02]], kind=[FLUID, WALL], value=[1500, 0])
    path = tmp_path / "sub" / "frame_0001.png"
    side.save_png(path, *args, t=0.14, is_dam=[False, True])
    with Image.open(path) as im:
        assert im.format == "PNG" and im.mode == "RGB"
        back = np.asarray(im)
    np.testing.assert_array_equal(back, side.render(*args, t=0.14, is_dam=[False, True]))
    side.save_png(path, *args, t=0.15)  # overwrite in place
    assert os.listdir(path.parent) == ["frame_0001.png"]  # no temporary left behind
    with pytest.raises(ValueError):
        side.save_png(tmp_path / "bad.png", *args, t=0.0, show=("nothing",))
    assert not (tmp_path / "bad.png").exists()


# ---------------------------------------------------------------------------- a real block
def _block(l0=0.004):
    c = (np.arange(40) + 0.5) * l0, (np.arange(30) + 0.5) * l0, (np.arange(25) + 0.5) * l0
    x = np.stack(np.meshgrid(*c, indexing="ij"), axis=-1).reshape(-1, 3)
    return x, np.array([40, 30, 25]) * l0


def test_30k_block_side_view_coverage():
    x, ext = _block()
    n = len(x)
    assert n == 30000
    r = Renderer3D((-0.02, -0.02, -0.02), (0.42, 0.42, 0.12), "side", 0.0, 2000.0, "Pa",
                   0.002, n, width_px=800)
    img = r.render(*arrays(x, value=1000 * 9.81 * (0.12 - x[:, 1])), t=0.0)
    count = int(drawn(r, img).sum())
    area = ext[0] * ext[1] * r.px_per_unit ** 2     # the block's x-y face in pixels
    # every z column projects onto the same lattice of discs: pi/4 of the face at least
    assert 0.75 * area < count < 1.02 * area
    # and the front layer is on top: visible particles have the largest z
    idx = r.index_image()
    assert np.allclose(x[idx[idx >= 0], 2], x[:, 2].max())


def test_30k_block_perspective_coverage():
    x, ext = _block()
    n = len(x)
    r = Renderer3D((-0.02, -0.02, -0.02), (0.42, 0.42, 0.12), "perspective", 0.0, 2000.0,
                   "Pa", 0.002, n, width_px=800)
    img = r.render(*arrays(x, value=1000 * 9.81 * (0.12 - x[:, 1])), t=0.0)
    count = int(drawn(r, img).sum())
    corners = np.array([[i * ext[0], j * ext[1], k * ext[2]]
                        for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    col, row, _, _ = r.project(corners)
    area = convex_hull_area(np.c_[col, row])        # the block's projected silhouette
    assert 0.9 * area < count < 1.1 * area
    # only the three faces seen from front-right-above show: front (max z), right (max x)
    # and top (max y) layers
    idx = r.index_image()
    vis = x[idx[idx >= 0]]
    mx = x.max(axis=0)
    on_face = np.isclose(vis[:, 0], mx[0]) | np.isclose(vis[:, 1], mx[1]) \
        | np.isclose(vis[:, 2], mx[2])
    assert on_face.mean() > 0.97

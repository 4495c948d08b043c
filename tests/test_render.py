"""Tests for the headless Taichi rasteriser (taichi_mps.render.frames)."""
import time

import matplotlib
import numpy as np
import pytest

from taichi_mps.core.kinds import DUMMY, FLUID, WALL
from taichi_mps.render.frames import FONT, Renderer, draw_text, text_width

WHITE = np.array([255, 255, 255], dtype=np.uint8)
L0 = 0.002


@pytest.fixture(scope="module")
def r():
    # 0.4 m tank plus 0.02 m margin each side, 800 px wide, radius 0.5*l0 -> 1.8 px discs
    return Renderer((-0.02, -0.02), (0.42, 0.42), 0.0, 3000.0, 0.5 * L0, 64, width_px=800)


@pytest.fixture(scope="module")
def big():
    # large discs (radius 0.01 m ~ 18 px) make colour and geometry checks robust
    return Renderer((0.0, 0.0), (0.4, 0.2), -500.0, 3000.0, 0.01, 100, width_px=400)


def one(x, y, kind=FLUID, p=0.0, dam=False, active=True):
    return (np.array([[x, y]]), np.array([kind]), np.array([dam]), np.array([p]),
            np.array([active]))


def plot(renderer, img):
    return img[:renderer.plot_height]


def non_white(a):
    return np.any(a != 255, axis=-1)


def cmap_rgb(p, p_min, p_max, name="viridis"):
    """matplotlib's own colour for pressure p on the scale, as uint8 RGB."""
    norm = matplotlib.colors.Normalize(vmin=p_min, vmax=p_max, clip=True)
    return np.array(matplotlib.colormaps[name](norm(p), bytes=True)[:3], dtype=np.uint8)


# ---------------------------------------------------------------------------- geometry
def test_shape_dtype_and_layout(r):
    img = r.render(*one(0.2, 0.2), t=0.0)
    assert img.dtype == np.uint8
    assert img.shape == (r.height, 800, 3)
    assert r.width == 800
    assert r.plot_height == 800  # square view -> square plot area
    assert r.band_height > 0 and r.height == r.plot_height + r.band_height


def test_aspect_ratio_follows_view(big):
    assert big.width == 400 and big.plot_height == 200
    img = big.render(np.zeros((0, 2)), np.zeros(0, int), np.zeros(0, bool), np.zeros(0),
                     np.zeros(0, bool), 0.0)
    assert img.shape == (big.height, 400, 3)
    assert not non_white(plot(big, img)).any()  # nothing to draw: plain background


def test_disc_position_and_size(big):
    x, y = 0.1, 0.05
    img = big.render(*one(x, y, p=0.0), t=0.0)
    drawn = non_white(plot(big, img))
    rows, cols = np.nonzero(drawn)
    row_c, col_c = big.world_to_pixel(x, y)
    assert drawn[row_c, col_c]
    # centroid at the expected pixel, area ~ pi R^2
    assert abs(rows.mean() - row_c) <= 1.0 and abs(cols.mean() - col_c) <= 1.0
    R = big.radius_px
    assert R == pytest.approx(0.01 * 400 / 0.4)
    assert abs(drawn.sum() - np.pi * R * R) < 0.1 * np.pi * R * R
    assert cols.max() - cols.min() + 1 == pytest.approx(2 * R, abs=1.5)
    # background elsewhere: far corner pixels are white
    assert np.all(plot(big, img)[0, -1] == WHITE) and np.all(plot(big, img)[-1, -1] == WHITE)


def test_tiny_particle_still_covers_its_pixel():
    rr = Renderer((0.0, 0.0), (1.0, 1.0), 0.0, 1.0, 1e-6, 4, width_px=100)
    img = rr.render(*one(0.5012, 0.5087, kind=WALL), t=0.0)
    drawn = non_white(plot(rr, img))
    assert drawn.sum() == 1
    assert drawn[rr.world_to_pixel(0.5012, 0.5087)]


def test_y_up(big):
    hi = non_white(plot(big, big.render(*one(0.2, 0.17), t=0.0)))
    lo = non_white(plot(big, big.render(*one(0.2, 0.03), t=0.0)))
    h = big.plot_height
    assert hi[: h // 2].sum() > 0 and hi[h // 2:].sum() == 0
    assert lo[h // 2:].sum() > 0 and lo[: h // 2].sum() == 0
    # x to the right
    right = non_white(plot(big, big.render(*one(0.35, 0.1), t=0.0)))
    assert right[:, big.width // 2:].sum() > 0 and right[:, : big.width // 2].sum() == 0


# ---------------------------------------------------------------------------- colours
@pytest.mark.parametrize("p", [-500.0, 3000.0, 1250.0, 0.0, 2999.0])
def test_fluid_colour_matches_colormap(big, p):
    img = big.render(*one(0.2, 0.1, p=p), t=0.0)
    rc = big.world_to_pixel(0.2, 0.1)
    np.testing.assert_array_equal(img[rc], cmap_rgb(p, -500.0, 3000.0))


def test_colour_scale_ends_and_clipping(big):
    lo = cmap_rgb(-500.0, -500.0, 3000.0)
    hi = cmap_rgb(3000.0, -500.0, 3000.0)
    assert not np.array_equal(lo, hi)
    np.testing.assert_array_equal(lo, big.lut[0])
    np.testing.assert_array_equal(hi, big.lut[-1])
    rc = big.world_to_pixel(0.2, 0.1)
    for p, want in [(-1e9, lo), (-501.0, lo), (3001.0, hi), (1e9, hi), (np.inf, hi)]:
        img = big.render(*one(0.2, 0.1, p=p), t=0.0)
        np.testing.assert_array_equal(img[rc], want, err_msg=f"p = {p}")


def test_other_colormap():
    rr = Renderer((0.0, 0.0), (0.4, 0.2), 0.0, 1.0, 0.01, 4, width_px=400, colormap="plasma")
    rc = rr.world_to_pixel(0.2, 0.1)
    img = rr.render(*one(0.2, 0.1, p=0.7), t=0.0)
    np.testing.assert_array_equal(img[rc], cmap_rgb(0.7, 0.0, 1.0, "plasma"))


def test_wall_dummy_dam_colours(big):
    rc = big.world_to_pixel(0.2, 0.1)
    wall = big.render(*one(0.2, 0.1, kind=WALL, p=2000.0), t=0.0)[rc]
    dummy = big.render(*one(0.2, 0.1, kind=DUMMY, p=2000.0), t=0.0)[rc]
    dam_wall = big.render(*one(0.2, 0.1, kind=WALL, dam=True), t=0.0)[rc]
    dam_fluid = big.render(*one(0.2, 0.1, kind=FLUID, p=2000.0, dam=True), t=0.0)[rc]
    np.testing.assert_array_equal(wall, Renderer.WALL_RGB)
    np.testing.assert_array_equal(dummy, Renderer.DUMMY_RGB)
    assert wall[0] == wall[1] == wall[2] and dummy[0] == dummy[1] == dummy[2]  # greys
    assert 60 <= dummy[0] < wall[0] <= 200  # mid grey, dummy darker
    np.testing.assert_array_equal(dam_wall, Renderer.DAM_RGB)
    np.testing.assert_array_equal(dam_fluid, Renderer.DAM_RGB)
    # the dam colour is not a grey and not in the colormap
    assert len(set(Renderer.DAM_RGB)) == 3
    assert np.abs(big.lut.astype(int) - np.array(Renderer.DAM_RGB)).sum(axis=1).min() > 40


def test_inactive_and_out_of_view_not_drawn(big):
    img = big.render(*one(0.2, 0.1, active=False), t=0.0)
    assert not non_white(plot(big, img)).any()
    x = np.array([[5.0, 0.1], [0.2, -3.0], [np.nan, 0.1], [1e30, -1e30]])
    n = len(x)
    img = big.render(x, np.zeros(n, int), np.zeros(n, bool), np.zeros(n), np.ones(n, bool), 0)
    assert not non_white(plot(big, img)).any()
    # active=None and is_dam=None mean all active / no dam
    img2 = big.render(np.array([[0.2, 0.1]]), [WALL], None, [0.0], None, 0.0)
    np.testing.assert_array_equal(img2[big.world_to_pixel(0.2, 0.1)], Renderer.WALL_RGB)


# ---------------------------------------------------------------------------- overlaps
def test_overlap_larger_index_on_top_2d(big):
    x = np.array([[0.2, 0.1], [0.2, 0.1]])
    rc = big.world_to_pixel(0.2, 0.1)
    a = big.render(x, [WALL, DUMMY], [False, False], [0, 0], [True, True], 0.0)
    b = big.render(x, [DUMMY, WALL], [False, False], [0, 0], [True, True], 0.0)
    np.testing.assert_array_equal(a[rc], Renderer.DUMMY_RGB)
    np.testing.assert_array_equal(b[rc], Renderer.WALL_RGB)


def test_3d_projection_nearest_on_top(big):
    # same x-y; smaller z is nearer and must be on top regardless of index order
    x = np.array([[0.2, 0.1, 0.05], [0.2, 0.1, 0.30]])
    rc = big.world_to_pixel(0.2, 0.1)
    a = big.render(x, [WALL, DUMMY], [False, False], [0, 0], [True, True], 0.0)
    np.testing.assert_array_equal(a[rc], Renderer.WALL_RGB)
    b = big.render(x[::-1], [DUMMY, WALL], [False, False], [0, 0], [True, True], 0.0)
    np.testing.assert_array_equal(b[rc], Renderer.WALL_RGB)
    # a single 3D particle draws exactly like its 2D projection
    three = big.render(np.array([[0.1, 0.05, 0.7]]), [FLUID], [False], [800.0], [True], 0.1)
    two = big.render(np.array([[0.1, 0.05]]), [FLUID], [False], [800.0], [True], 0.1)
    np.testing.assert_array_equal(three, two)


def test_determinism():
    rng = np.random.default_rng(0)
    n = 3000
    rr = Renderer((0.0, 0.0), (0.4, 0.4), 0.0, 3000.0, 0.004, n, width_px=300)
    x = rng.uniform(0.0, 0.4, (n, 2))
    kind = rng.integers(0, 3, n)
    dam = rng.random(n) < 0.1
    p = rng.uniform(-1000, 4000, n)
    act = rng.random(n) < 0.9
    a = rr.render(x, kind, dam, p, act, 0.25)
    b = rr.render(x, kind, dam, p, act, 0.25)
    assert a.tobytes() == b.tobytes()
    # rendering something else in between does not leak into the next frame
    rr.render(x[:10] + 0.01, kind[:10], dam[:10], p[:10], act[:10], 9.0)
    c = rr.render(x, kind, dam, p, act, 0.25)
    assert a.tobytes() == c.tobytes()


# ---------------------------------------------------------------------------- text / legend
def test_time_stamp_changes_pixels(r):
    args = one(0.2, 0.2)
    a = r.render(*args, t=0.140)
    b = r.render(*args, t=0.150)
    c = r.render(*args, t=0.140)
    assert a.tobytes() == c.tobytes()
    diff = np.any(a != b, axis=-1)
    assert diff.sum() > 0
    assert not diff[:r.plot_height].any()  # the stamp lives in the band, not on particles


def test_colour_bar_and_labels(r):
    img = r.render(*one(0.2, 0.2), t=0.0)
    band = img[r.plot_height:]
    colours = {tuple(c) for c in band.reshape(-1, 3)}
    assert tuple(r.lut[0]) in colours and tuple(r.lut[-1]) in colours
    assert (0, 0, 0) in colours  # text ink
    assert r.min_label == "0" and r.max_label == "3000 Pa"
    # labels are drawn: the band changes when the scale does
    other = Renderer((-0.02, -0.02), (0.42, 0.42), 0.0, 5000.0, 0.001, 64, width_px=800)
    img2 = other.render(*one(0.2, 0.2), t=0.0)
    assert other.max_label == "5000 Pa"
    assert np.any(img2[r.plot_height:] != band)


def test_narrow_image_layout():
    rr = Renderer((0.0, 0.0), (0.1, 0.4), -20.0, 1.5e6, 0.001, 8, width_px=120)
    img = rr.render(*one(0.05, 0.2), t=12.5)
    assert img.shape == (rr.height, 120, 3)
    assert rr.max_label == "1.5e+06 Pa" and rr.min_label == "-20"
    band = img[rr.plot_height:]
    assert np.any(np.all(band == 0, axis=-1))  # text ink present


def test_font_has_needed_glyphs_and_draws():
    for ch in "0123456789.-+e= tsPapx":
        assert ch in FONT and FONT[ch].shape == (7, 5)
        if ch != " ":
            assert FONT[ch].any()
    assert len({FONT[c].tobytes() for c in "0123456789"}) == 10
    img = np.full((20, 80, 3), 255, np.uint8)
    draw_text(img, "t = 1.0 s", 1, 1, scale=2)
    ink = np.all(img == 0, axis=-1)
    assert ink.any() and not ink[:, text_width("t = 1.0 s", 2) + 1:].any()
    assert text_width("ab", 3) == (6 * 2 - 1) * 3


# ---------------------------------------------------------------------------- IO / errors
def test_save_png_roundtrip(tmp_path, r):
    from PIL import Image

    args = (np.array([[0.1, 0.1], [0.3, 0.05]]), [FLUID, WALL], [False, True], [1500.0, 0.0],
            [True, True])
    path = tmp_path / "sub" / "frame_0001.png"
    r.save_png(path, *args, t=0.14)
    with Image.open(path) as im:
        assert im.format == "PNG" and im.mode == "RGB"
        back = np.asarray(im)
    np.testing.assert_array_equal(back, r.render(*args, t=0.14))


def test_errors():
    rr = Renderer((0.0, 0.0), (0.4, 0.4), 0.0, 1.0, 0.001, 3, width_px=100)
    n = 4
    with pytest.raises(ValueError):
        rr.render(np.zeros((n, 2)), np.zeros(n, int), np.zeros(n, bool), np.zeros(n),
                  np.ones(n, bool), 0.0)
    with pytest.raises(ValueError):  # length mismatch
        rr.render(np.zeros((2, 2)), np.zeros(3, int), np.zeros(2, bool), np.zeros(2),
                  np.ones(2, bool), 0.0)
    with pytest.raises(ValueError):  # bad dimension
        rr.render(np.zeros((2, 4)), np.zeros(2, int), np.zeros(2, bool), np.zeros(2),
                  np.ones(2, bool), 0.0)
    with pytest.raises(ValueError):  # unknown kind
        rr.render(np.zeros((1, 2)), [7], [False], [0.0], [True], 0.0)
    with pytest.raises(ValueError):
        Renderer((0.0, 0.0), (0.4, 0.4), 1.0, 1.0, 0.001, 3)  # empty pressure scale
    with pytest.raises(ValueError):
        Renderer((0.0, 0.0), (0.0, 0.4), 0.0, 1.0, 0.001, 3)  # empty view
    # exactly max_particles is fine
    img = rr.render(np.full((3, 2), 0.2), np.zeros(3, int), np.zeros(3, bool), np.zeros(3),
                    np.ones(3, bool), 0.0)
    assert img.shape == (rr.height, 100, 3)


def test_10k_particles_fast():
    l0 = 0.002
    xs, ys = np.meshgrid(np.arange(l0 / 2, 0.2, l0), np.arange(l0 / 2, 0.2, l0))
    x = np.c_[xs.ravel(), ys.ravel()]
    n = len(x)
    assert n == 10000
    rr = Renderer((-0.02, -0.02), (0.42, 0.42), 0.0, 2000.0, 0.5 * l0, n, width_px=800)
    args = (x, np.zeros(n, int), np.zeros(n, bool), 1000 * 9.81 * (0.2 - x[:, 1]),
            np.ones(n, bool))
    rr.render(*args, t=0.0)  # compile
    best = min(_timed(rr, args) for _ in range(5))
    assert best < 0.1, f"10k-particle render took {best:.3f} s"


def _timed(rr, args):
    t0 = time.perf_counter()
    rr.render(*args, t=0.0)
    return time.perf_counter() - t0

"""Headless Taichi rasteriser for PNG frames of a (2D or x-y projected 3D) particle state.

No window, no ti.GUI and no matplotlib plotting: particles are splatted as discs into an
index buffer by a Taichi kernel (overlaps resolved deterministically with ``atomic_max`` of
the draw rank, so the particle drawn last wins), a second kernel colours the pixels from a
palette field (the colormap sampled once from matplotlib plus the fixed wall/dummy/dam
colours). The colour bar, its labels and the time stamp are drawn on the host with a small
embedded 5x7 bitmap font. ``ti.init`` is never called here: the application initialises
Taichi once per process before creating a :class:`Renderer`.

Image layout (``H x W`` pixels, ``W == width_px``)::

    +--------------------------------+  row 0
    |  plot area: the view box,      |
    |  y up, same scale in x and y   |  plot_height rows
    +--------------------------------+
    | [colour bar======]  t = 0.140 s|  band_height rows
    |  0            3000 Pa          |
    +--------------------------------+  row H-1
"""

import os

import numpy as np
import taichi as ti

from taichi_mps.core.kinds import DUMMY, FLUID, WALL

__all__ = ["Renderer", "draw_text", "text_width", "FONT"]

# --------------------------------------------------------------------------------------
# 5x7 bitmap font ('#' = ink). Each glyph is 7 rows of 5 columns; advance is 6 columns.
# --------------------------------------------------------------------------------------
_GLYPHS = {
    " ": [".....", ".....", ".....", ".....", ".....", ".....", "....."],
    "0": [".###.", "#...#", "#..##", "#.#.#", "##..#", "#...#", ".###."],
    "1": ["..#..", ".##..", "..#..", "..#..", "..#..", "..#..", ".###."],
    "2": [".###.", "#...#", "....#", "...#.", "..#..", ".#...", "#####"],
    "3": ["#####", "...#.", "..#..", "...#.", "....#", "#...#", ".###."],
    "4": ["...#.", "..##.", ".#.#.", "#..#.", "#####", "...#.", "...#."],
    "5": ["#####", "#....", "####.", "....#", "....#", "#...#", ".###."],
    "6": ["..##.", ".#...", "#....", "####.", "#...#", "#...#", ".###."],
    "7": ["#####", "....#", "...#.", "..#..", ".#...", ".#...", ".#..."],
    "8": [".###.", "#...#", "#...#", ".###.", "#...#", "#...#", ".###."],
    "9": [".###.", "#...#", "#...#", ".####", "....#", "...#.", ".##.."],
    ".": [".....", ".....", ".....", ".....", ".....", ".##..", ".##.."],
    ",": [".....", ".....", ".....", ".....", ".##..", "..#..", ".#..."],
    "-": [".....", ".....", ".....", "#####", ".....", ".....", "....."],
    "+": [".....", "..#..", "..#..", "#####", "..#..", "..#..", "....."],
    "=": [".....", ".....", "#####", ".....", "#####", ".....", "....."],
    ":": [".....", ".##..", ".##..", ".....", ".##..", ".##..", "....."],
    "/": [".....", "....#", "...#.", "..#..", ".#...", "#....", "....."],
    "(": ["...#.", "..#..", ".#...", ".#...", ".#...", "..#..", "...#."],
    ")": [".#...", "..#..", "...#.", "...#.", "...#.", "..#..", ".#..."],
    "%": ["##...", "##..#", "...#.", "..#..", ".#...", "#..##", "...##"],
    "?": [".###.", "#...#", "....#", "...#.", "..#..", ".....", "..#.."],
    "a": [".....", ".....", ".###.", "....#", ".####", "#...#", ".####"],
    "b": ["#....", "#....", "#.##.", "##..#", "#...#", "#...#", "####."],
    "c": [".....", ".....", ".###.", "#....", "#....", "#...#", ".###."],
    "d": ["....#", "....#", ".##.#", "#..##", "#...#", "#...#", ".####"],
    "e": [".....", ".....", ".###.", "#...#", "#####", "#....", ".###."],
    "f": ["..##.", ".#..#", ".#...", "###..", ".#...", ".#...", ".#..."],
    "g": [".....", ".####", "#...#", "#...#", ".####", "....#", ".###."],
    "h": ["#....", "#....", "#.##.", "##..#", "#...#", "#...#", "#...#"],
    "i": ["..#..", ".....", ".##..", "..#..", "..#..", "..#..", ".###."],
    "j": ["...#.", ".....", "..##.", "...#.", "...#.", "#..#.", ".##.."],
    "k": ["#....", "#....", "#..#.", "#.#..", "##...", "#.#..", "#..#."],
    "l": [".##..", "..#..", "..#..", "..#..", "..#..", "..#..", ".###."],
    "m": [".....", ".....", "##.#.", "#.#.#", "#.#.#", "#...#", "#...#"],
    "n": [".....", ".....", "#.##.", "##..#", "#...#", "#...#", "#...#"],
    "o": [".....", ".....", ".###.", "#...#", "#...#", "#...#", ".###."],
    "p": [".....", ".....", "####.", "#...#", "####.", "#....", "#...."],
    "q": [".....", ".....", ".##.#", "#..##", ".####", "....#", "....#"],
    "r": [".....", ".....", "#.##.", "##..#", "#....", "#....", "#...."],
    "s": [".....", ".....", ".###.", "#....", ".###.", "....#", "####."],
    "t": [".#...", ".#...", "###..", ".#...", ".#...", ".#..#", "..##."],
    "u": [".....", ".....", "#...#", "#...#", "#...#", "#..##", ".##.#"],
    "v": [".....", ".....", "#...#", "#...#", "#...#", ".#.#.", "..#.."],
    "w": [".....", ".....", "#...#", "#...#", "#.#.#", "#.#.#", ".#.#."],
    "x": [".....", ".....", "#...#", ".#.#.", "..#..", ".#.#.", "#...#"],
    "y": [".....", ".....", "#...#", "#...#", ".####", "....#", ".###."],
    "z": [".....", ".....", "#####", "...#.", "..#..", ".#...", "#####"],
    "A": [".###.", "#...#", "#...#", "#####", "#...#", "#...#", "#...#"],
    "B": ["####.", "#...#", "#...#", "####.", "#...#", "#...#", "####."],
    "C": [".###.", "#...#", "#....", "#....", "#....", "#...#", ".###."],
    "D": ["###..", "#..#.", "#...#", "#...#", "#...#", "#..#.", "###.."],
    "E": ["#####", "#....", "#....", "####.", "#....", "#....", "#####"],
    "F": ["#####", "#....", "#....", "####.", "#....", "#....", "#...."],
    "G": [".###.", "#...#", "#....", "#.###", "#...#", "#...#", ".####"],
    "H": ["#...#", "#...#", "#...#", "#####", "#...#", "#...#", "#...#"],
    "I": [".###.", "..#..", "..#..", "..#..", "..#..", "..#..", ".###."],
    "J": ["..###", "...#.", "...#.", "...#.", "...#.", "#..#.", ".##.."],
    "K": ["#...#", "#..#.", "#.#..", "##...", "#.#..", "#..#.", "#...#"],
    "L": ["#....", "#....", "#....", "#....", "#....", "#....", "#####"],
    "M": ["#...#", "##.##", "#.#.#", "#.#.#", "#...#", "#...#", "#...#"],
    "N": ["#...#", "#...#", "##..#", "#.#.#", "#..##", "#...#", "#...#"],
    "O": [".###.", "#...#", "#...#", "#...#", "#...#", "#...#", ".###."],
    "P": ["####.", "#...#", "#...#", "####.", "#....", "#....", "#...."],
    "Q": [".###.", "#...#", "#...#", "#...#", "#.#.#", "#..#.", ".##.#"],
    "R": ["####.", "#...#", "#...#", "####.", "#.#..", "#..#.", "#...#"],
    "S": [".####", "#....", "#....", ".###.", "....#", "....#", "####."],
    "T": ["#####", "..#..", "..#..", "..#..", "..#..", "..#..", "..#.."],
    "U": ["#...#", "#...#", "#...#", "#...#", "#...#", "#...#", ".###."],
    "V": ["#...#", "#...#", "#...#", "#...#", "#...#", ".#.#.", "..#.."],
    "W": ["#...#", "#...#", "#...#", "#.#.#", "#.#.#", "#.#.#", ".#.#."],
    "X": ["#...#", "#...#", ".#.#.", "..#..", ".#.#.", "#...#", "#...#"],
    "Y": ["#...#", "#...#", "#...#", ".#.#.", "..#..", "..#..", "..#.."],
    "Z": ["#####", "....#", "...#.", "..#..", ".#...", "#....", "#####"],
}

GLYPH_W, GLYPH_H, GLYPH_ADVANCE = 5, 7, 6

#: char -> (7, 5) bool array. Characters not in the font are drawn as '?'.
FONT = {ch: np.array([[c == "#" for c in row] for row in rows], dtype=bool)
        for ch, rows in _GLYPHS.items()}


def text_width(text: str, scale: int) -> int:
    """Width in pixels of ``text`` drawn with :func:`draw_text` at integer ``scale``."""
    if not text:
        return 0
    return (GLYPH_ADVANCE * len(text) - (GLYPH_ADVANCE - GLYPH_W)) * scale


def draw_text(img: np.ndarray, text: str, x0: int, y0: int, scale: int = 1,
              color=(0, 0, 0)) -> None:
    """Draw ``text`` into ``img`` (H, W, 3 uint8) in place; (x0, y0) is the top-left pixel
    (column, row) of the first glyph. Ink only (transparent background), clipped to ``img``."""
    h, w = img.shape[:2]
    scale = max(1, int(scale))
    col = np.asarray(color, dtype=np.uint8)
    for k, ch in enumerate(text):
        glyph = FONT.get(ch, FONT["?"])
        mask = np.repeat(np.repeat(glyph, scale, axis=0), scale, axis=1)
        gx = int(x0) + k * GLYPH_ADVANCE * scale
        gy = int(y0)
        # clip the glyph box against the image
        r0, c0 = max(0, gy), max(0, gx)
        r1, c1 = min(h, gy + mask.shape[0]), min(w, gx + mask.shape[1])
        if r0 >= r1 or c0 >= c1:
            continue
        sub = mask[r0 - gy:r1 - gy, c0 - gx:c1 - gx]
        img[r0:r1, c0:c1][sub] = col


def _fmt_value(v: float) -> str:
    """Compact label for a colour-scale end: 0 -> '0', 3000 -> '3000', 1.5e6 -> '1.5e+06'."""
    return f"{float(v) + 0.0:.6g}"


PRESSURE_COLORMAP = "viridis"
"""The one colour map of pressure in frames and figures: perceptually uniform (equal steps of pressure
look like equal steps of colour), readable in grey and by colour-blind readers, unlike jet."""


def _as_colormap(colormap):
    import matplotlib

    if isinstance(colormap, str):
        return matplotlib.colormaps[colormap]
    return colormap  # a matplotlib.colors.Colormap instance


def make_band(W, lut, vmin, vmax, label, background, text_rgb, both_ends=True):
    """The band under the plot: colour bar (1 px dark frame), its min and max labels (the max
    with the unit ``label``) and the place of the time stamp.

    Returns (band, scale, min_label, max_label, time_anchor, bar_box) where time_anchor is
    (align, col, row relative to the band top) and bar_box (row, col, h, w) in the band."""
    s = max(1, int(round(W / 400)))
    pad, margin = 3 * s, 4 * s
    bar_h, gap, txt_h = 6 * s, 2 * s, GLYPH_H * s
    min_label = _fmt_value(vmin)
    max_label = _fmt_value(vmax) + (f" {label}" if label else "")
    n_lut = lut.shape[0]
    bar_w = max(16, min(W // 2, 256 * s))
    bar_x0 = margin
    labels_w = text_width(min_label, s) + 2 * GLYPH_ADVANCE * s + text_width(max_label, s)
    left_w = max(bar_w, labels_w)
    time_w = text_width("t = 9999.999 s", s)
    row1_h = pad + bar_h + gap + txt_h + pad
    side_by_side = bar_x0 + left_w + 2 * margin + time_w <= W - margin
    band_h = row1_h if side_by_side else row1_h + txt_h + pad

    band = np.empty((band_h, W, 3), dtype=np.uint8)
    band[:] = background
    bar_top = pad
    if both_ends:   # both ends of the colormap appear at the ends of the bar, whatever its width
        ramp = lut[np.rint(np.arange(bar_w) * (n_lut - 1) / (bar_w - 1)).astype(int)]
    else:           # the 2D frames' bar: entry k * n_lut // bar_w (the last one missing at some widths)
        ramp = lut[np.minimum(np.arange(bar_w) * n_lut // bar_w, n_lut - 1)]
    band[bar_top:bar_top + bar_h, bar_x0:bar_x0 + bar_w] = ramp[None, :, :]
    frame = (64, 64, 64)
    band[bar_top - 1, bar_x0 - 1:bar_x0 + bar_w + 1] = frame
    band[bar_top + bar_h, bar_x0 - 1:bar_x0 + bar_w + 1] = frame
    band[bar_top - 1:bar_top + bar_h + 1, bar_x0 - 1] = frame
    band[bar_top - 1:bar_top + bar_h + 1, bar_x0 + bar_w] = frame
    lab_y = bar_top + bar_h + gap
    draw_text(band, min_label, bar_x0, lab_y, s, text_rgb)
    max_x = max(bar_x0 + bar_w - text_width(max_label, s),
                bar_x0 + text_width(min_label, s) + 2 * GLYPH_ADVANCE * s)
    draw_text(band, max_label, max_x, lab_y, s, text_rgb)
    if side_by_side:  # right-aligned, vertically centred in the first row of the band
        anchor = ("right", W - margin, (row1_h - txt_h) // 2)
    else:  # narrow image: a second line under the colour bar
        anchor = ("left", bar_x0, row1_h)
    return band, s, min_label, max_label, anchor, (bar_top, bar_x0, bar_h, bar_w)


def draw_time(img, t, anchor, scale, rgb):
    """``t = 0.123 s`` at anchor (align, x, y): left-aligned at x, or right-aligned to end at x."""
    label = f"t = {float(t):.3f} s"
    align, ax, ay = anchor
    if align == "right":
        ax = ax - text_width(label, scale)
    draw_text(img, label, ax, ay, scale, rgb)


def particle_arrays(x, dims, max_particles, kind, value, value_name, is_dam, active):
    """The inputs of a frame as arrays, checked: x (N, D) with D in ``dims``, and kind, the
    colour value, is_dam (None = none) and active (None = all) of N entries each."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] not in dims:
        raise ValueError(f"x must have shape {' or '.join(f'(N, {d})' for d in dims)}, got {x.shape}")
    n = x.shape[0]
    if n > max_particles:
        raise ValueError(f"{n} particles exceed max_particles={max_particles}")
    kind = np.asarray(kind).reshape(-1)
    value = np.asarray(value, dtype=np.float64).reshape(-1)
    is_dam = np.zeros(n, dtype=bool) if is_dam is None else np.asarray(is_dam, dtype=bool).reshape(-1)
    active = np.ones(n, dtype=bool) if active is None else np.asarray(active, dtype=bool).reshape(-1)
    for name, arr in (("kind", kind), (value_name, value), ("is_dam", is_dam), ("active", active)):
        if arr.shape[0] != n:
            raise ValueError(f"{name} has {arr.shape[0]} entries, x has {n}")
    if n and not np.all(np.isin(kind, (FLUID, WALL, DUMMY))):
        raise ValueError("kind entries must be 0 (FLUID), 1 (WALL) or 2 (DUMMY)")
    return x, kind, value, is_dam, active


@ti.func
def disc_bounds(px, py, R, h, w):
    """Pixel holding a disc's centre (cc, rc) and the clipped pixel box it covers (c0..c1, r0..r1)."""
    cc = ti.cast(ti.floor(px), ti.i32)
    rc = ti.cast(ti.floor(py), ti.i32)
    c0 = ti.max(0, ti.cast(ti.floor(px - R), ti.i32))
    c1 = ti.min(w - 1, ti.cast(ti.floor(px + R), ti.i32))
    r0 = ti.max(0, ti.cast(ti.floor(py - R), ti.i32))
    r1 = ti.min(h - 1, ti.cast(ti.floor(py + R), ti.i32))
    return cc, rc, c0, c1, r0, r1


# --------------------------------------------------------------------------------------
@ti.data_oriented
class Renderer:
    """Headless particle rasteriser producing (H, W, 3) uint8 RGB frames.

    Parameters
    ----------
    view_min, view_max : (x, y) world box in metres shown in the plot area (extra entries,
        e.g. a z component, are ignored). ``W == width_px``; the plot height is
        ``round((view_max[1]-view_min[1]) * width_px / (view_max[0]-view_min[0]))`` and a
        band for the colour bar and time stamp is added at the bottom.
    p_min, p_max : fixed pressure colour scale in Pa (``p_max > p_min``); pressures outside
        are clipped to the ends of the colormap.
    particle_radius : disc radius in metres (typically ``0.5 * l0``). A pixel is covered
        when its centre lies within the radius; the pixel holding the particle centre is
        always covered, so particles never vanish at small zoom.
    max_particles : capacity of the internal Taichi fields (``render`` raises ValueError
        for more particles).
    width_px : image width in pixels.
    colormap : matplotlib colormap name (or Colormap instance), sampled once at 256 entries.
    """

    BACKGROUND_RGB = (255, 255, 255)
    WALL_RGB = (128, 128, 128)
    DUMMY_RGB = (96, 96, 96)
    DAM_RGB = (190, 100, 30)
    TEXT_RGB = (0, 0, 0)
    LUT_SIZE = 256

    # palette codes beyond the colormap entries 0..255
    _C_WALL, _C_DUMMY, _C_DAM, _C_BG = 256, 257, 258, 259

    def __init__(self, view_min, view_max, p_min, p_max, particle_radius, max_particles,
                 width_px=800, colormap=PRESSURE_COLORMAP):
        vmin = np.asarray(view_min, dtype=np.float64).reshape(-1)
        vmax = np.asarray(view_max, dtype=np.float64).reshape(-1)
        if vmin.size < 2 or vmax.size < 2:
            raise ValueError("view_min and view_max need (x, y)")
        vmin, vmax = vmin[:2], vmax[:2]
        if not (np.all(np.isfinite(vmin)) and np.all(np.isfinite(vmax))
                and np.all(vmax > vmin)):
            raise ValueError(f"empty or invalid view box {vmin} .. {vmax}")
        if not (np.isfinite(p_min) and np.isfinite(p_max) and p_max > p_min):
            raise ValueError(f"need p_max > p_min, got {p_min}, {p_max}")
        if not (np.isfinite(particle_radius) and particle_radius > 0):
            raise ValueError(f"particle_radius must be > 0, got {particle_radius}")
        if int(max_particles) < 1:
            raise ValueError("max_particles must be >= 1")
        if int(width_px) < 32:
            raise ValueError("width_px must be >= 32")

        self.view_min = (float(vmin[0]), float(vmin[1]))
        self.view_max = (float(vmax[0]), float(vmax[1]))
        self.p_min, self.p_max = float(p_min), float(p_max)
        self.particle_radius = float(particle_radius)
        self.max_particles = int(max_particles)
        self.width = int(width_px)
        self.px_per_m = self.width / (vmax[0] - vmin[0])
        self.plot_height = max(1, int(round((vmax[1] - vmin[1]) * self.px_per_m)))
        self.radius_px = self.particle_radius * self.px_per_m

        # ---- colormap lookup table (matplotlib's own byte conversion) ----
        cmap = _as_colormap(colormap)
        self.colormap_name = getattr(cmap, "name", str(colormap))
        lut = cmap.resampled(self.LUT_SIZE)(np.arange(self.LUT_SIZE), bytes=True)
        self.lut = np.ascontiguousarray(lut[:, :3], dtype=np.uint8)  # (256, 3)
        palette = np.zeros((self._C_BG + 1, 3), dtype=np.uint8)
        palette[:self.LUT_SIZE] = self.lut
        palette[self._C_WALL] = self.WALL_RGB
        palette[self._C_DUMMY] = self.DUMMY_RGB
        palette[self._C_DAM] = self.DAM_RGB
        palette[self._C_BG] = self.BACKGROUND_RGB

        # ---- Taichi fields ----
        self._palette = ti.field(ti.u8, shape=palette.shape)
        self._palette.from_numpy(palette)
        self._pos = ti.Vector.field(2, dtype=ti.f32, shape=self.max_particles)  # pixel units
        self._code = ti.field(ti.i32, shape=self.max_particles)  # palette index per rank
        self._idx = ti.field(ti.i32, shape=(self.plot_height, self.width))  # winner rank
        self._img = ti.field(ti.u8, shape=(self.plot_height, self.width, 3))  # rows top-down

        self._layout_band()

    # ------------------------------------------------------------------ layout (host)
    def _layout_band(self):
        (self._band, self.font_scale, self.min_label, self.max_label, anchor,
         bar) = make_band(self.width, self.lut, self.p_min, self.p_max, "Pa", self.BACKGROUND_RGB, self.TEXT_RGB,
                          both_ends=False)
        self.band_height = self._band.shape[0]
        self.height = self.plot_height + self.band_height
        self._bar_box = (self.plot_height + bar[0],) + bar[1:]          # row, col, h, w
        self._time_anchor = (anchor[0], anchor[1], self.plot_height + anchor[2])

    def world_to_pixel(self, x, y):
        """(row, col) of the image pixel containing world point (x, y) (may lie outside)."""
        col = int(np.floor((x - self.view_min[0]) * self.px_per_m))
        row_up = int(np.floor((y - self.view_min[1]) * self.px_per_m))
        return self.plot_height - 1 - row_up, col

    # ------------------------------------------------------------------ Taichi kernels
    @ti.kernel
    def _load(self, pos: ti.types.ndarray(), code: ti.types.ndarray(), m: ti.i32):
        for i in range(m):
            self._pos[i] = ti.Vector([pos[i, 0], pos[i, 1]])
            self._code[i] = code[i]

    @ti.kernel
    def _clear(self):
        for r, c in self._idx:
            self._idx[r, c] = -1

    @ti.kernel
    def _splat(self, m: ti.i32, radius: ti.f32):
        # rows here count upwards from the bottom of the plot area (y up)
        h, w = self._idx.shape[0], self._idx.shape[1]
        half = ti.cast(0.5, ti.f32)
        r2 = radius * radius
        for i in range(m):
            px = self._pos[i][0]
            py = self._pos[i][1]
            cc, rc, c0, c1, r0, r1 = disc_bounds(px, py, radius, h, w)
            for r in range(r0, r1 + 1):
                dy = ti.cast(r, ti.f32) + half - py
                for c in range(c0, c1 + 1):
                    dx = ti.cast(c, ti.f32) + half - px
                    if dx * dx + dy * dy <= r2 or (r == rc and c == cc):
                        ti.atomic_max(self._idx[r, c], i)

    @ti.kernel
    def _shade(self):
        h = self._idx.shape[0]
        for r, c in self._idx:
            k = self._idx[r, c]
            code = self._C_BG
            if k >= 0:
                code = self._code[k]
            row = h - 1 - r  # flip: image row 0 is the top
            for ch in ti.static(range(3)):
                self._img[row, c, ch] = self._palette[code, ch]

    # ------------------------------------------------------------------ public API
    def render(self, x, kind, is_dam, p, active, t) -> np.ndarray:
        """Rasterise one frame; returns a new (H, W, 3) uint8 RGB array.

        x: (N, 2) or (N, 3) positions in metres (3D is projected onto x-y, larger z drawn
        first so smaller z ends on top); kind: (N,) ints 0 FLUID / 1 WALL / 2 DUMMY;
        is_dam: (N,) bool or None; p: (N,) pressure in Pa; active: (N,) bool or None
        (None = all); t: simulated time in s. Among overlapping discs the one drawn last
        wins: the larger index in 2D, the smaller z (ties: larger index) in 3D.
        """
        x, kind, p, is_dam, active = particle_arrays(x, (2, 3), self.max_particles, kind, p, "p", is_dam, active)

        s = self.px_per_m
        R = self.radius_px
        px = (x[:, 0] - self.view_min[0]) * s
        py = (x[:, 1] - self.view_min[1]) * s
        keep = active & np.isfinite(px) & np.isfinite(py)
        if x.shape[1] == 3:
            keep &= np.isfinite(x[:, 2])
        with np.errstate(invalid="ignore"):
            keep &= (px + R >= 0) & (px - R <= self.width) \
                & (py + R >= 0) & (py - R <= self.plot_height)
        order = np.flatnonzero(keep)
        if x.shape[1] == 3 and order.size:
            order = order[np.argsort(-x[order, 2], kind="stable")]
        m = int(order.size)

        self._clear()
        if m:
            k = kind[order]
            pn = (p[order] - self.p_min) / (self.p_max - self.p_min)
            pn = np.clip(np.nan_to_num(pn, nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0)
            lut_i = np.minimum((pn * self.LUT_SIZE).astype(np.int32), self.LUT_SIZE - 1)
            code = np.where(k == FLUID, lut_i,
                            np.where(k == WALL, self._C_WALL, self._C_DUMMY)).astype(np.int32)
            code[is_dam[order]] = self._C_DAM
            pos = np.empty((m, 2), dtype=np.float32)
            pos[:, 0] = px[order]
            pos[:, 1] = py[order]
            self._load(pos, np.ascontiguousarray(code), m)
            self._splat(m, R)
        self._shade()

        out = np.empty((self.height, self.width, 3), dtype=np.uint8)
        out[:self.plot_height] = self._img.to_numpy()
        out[self.plot_height:] = self._band
        self._draw_time(out, t)
        return out

    def _draw_time(self, img, t):
        draw_time(img, t, self._time_anchor, self.font_scale, self.TEXT_RGB)

    def save_png(self, path, x, kind, is_dam, p, active, t) -> None:
        """Render a frame and write it to ``path`` as an RGB PNG (parent folders created)."""
        from PIL import Image

        img = self.render(x, kind, is_dam, p, active, t)
        parent = os.path.dirname(os.fspath(path))
        if parent:
            os.makedirs(parent, exist_ok=True)
        Image.fromarray(img).save(path, format="PNG")

"""Headless Taichi renderer for 3D particle states: shaded spheres with a per-pixel z-buffer.

No window, no ti.GUI and no matplotlib plotting (matplotlib only samples the colormap once,
as in :mod:`taichi_mps.render.frames`). ``ti.init`` is never called here: the application
initialises Taichi once per process before creating a :class:`Renderer3D`.

Algorithm (one frame)
---------------------
1. Host (numpy, f64): select the particles to draw (active, finite position, not DUMMY,
   kind listed in ``show``, near walls culled, on screen, in front of the camera) and
   project each centre to continuous pixel coordinates, a pixel radius and a view depth.

   * ``view="perspective"``: pinhole camera looking at the box centre from azimuth /
     elevation; a centre at view depth ``zc`` lands at ``f * (xc, yc) / zc`` and its disc
     radius is ``f * r / zc`` (farther spheres are smaller).
   * ``view="side"``: orthographic projection onto x-y, x to the right, y up, camera at
     +z looking along -z; view depth is ``-z`` (larger z is nearer) and every sphere has the
     same pixel radius.

   (The perspective disc is the circle of radius ``f * r / zc``, not the slightly elliptic
   exact outline of an off-axis sphere: 3.5 % wider 15 degrees off axis, sub-pixel for
   spheres a few pixels across.)
   The drawn particles get a canonical rank from a sort on (position, colour code), so the
   result does not depend on the order the particles are given in.
2. Splat kernel (Taichi, parallel over particles): every sphere visits the pixels of its
   disc and computes *its own* depth at that pixel, ``zc - r * sqrt(1 - q^2)`` (``q`` = the
   pixel's distance from the projected centre over the pixel radius), i.e. the front
   surface of the sphere (measured along the view axis, the ray's slight obliquity in
   perspective ignored). The depth is quantised to 24 bits over the frame's depth range and
   packed with the rank into an i64 key ``depth << 32 | rank``; ``ti.atomic_min`` keeps the
   nearest surface per pixel, ties going to the lower rank. This is a true z-buffer:
   intersecting spheres show their intersection curve, not a painter's-order overlap.
3. Shade kernel (parallel over pixels): the winning rank's sphere normal at the pixel
   (camera space, from the offset to the projected centre) gives a Lambert factor
   ``AMBIENT + (1 - AMBIENT) * max(0, n . LIGHT_DIR)`` with a fixed light direction in
   camera space (upper left, towards the viewer) that scales the particle's base colour:
   the colormap colour of its value for FLUID, light grey for WALL, orange-brown for dam
   particles. Empty pixels are white.
4. Host: the colour bar band (colour bar, min/max labels with unit, ``t = ... s``) is drawn
   below the plot area with the 5x7 bitmap font of :mod:`taichi_mps.render.frames`.

Wall culling (``cull_walls=True``, the default): a WALL particle (dam plate included) is not
drawn when it lies beyond a face of the tank box ``tank_min .. tank_max`` on the camera's
side, on any axis along which the camera itself lies outside the tank slab: with the camera
at ``c``, for each axis ``a``, if ``c[a] > tank_max[a]`` walls with ``x[a] > tank_max[a]`` are
dropped, and if ``c[a] < tank_min[a]`` walls with ``x[a] < tank_min[a]`` are dropped. The
tank's wall particles sit at (i + 1/2) l0 outside the inner box, so with the inner box as
``tank_min/tank_max`` this removes exactly the near walls (and their corner/edge parts). For
the side view the camera is at +infinity in z only, so just the front wall (z > tank_max z)
goes; the default perspective camera (front-right-above) loses the front (z), right (x) and
a lid (y, none for the open tank) and keeps the floor, the left and the back walls.

Image layout (``H x W`` pixels, ``W == width_px``)::

    +--------------------------------+  row 0
    |  plot area: the projected box  |
    |  (tight bounding rectangle)    |  plot_height rows
    +--------------------------------+
    | [colour bar======]  t = 0.140 s|  band_height rows
    |  0            3000 Pa          |
    +--------------------------------+  row H-1
"""

import math
import os
import tempfile

import numpy as np
import taichi as ti

from taichi_mps.core.kinds import DUMMY, WALL
from taichi_mps.render.frames import PRESSURE_COLORMAP, _as_colormap, disc_bounds, draw_time, make_band, particle_arrays

__all__ = ["Renderer3D"]

_DEPTH_BITS = 24
_RANK_BITS = 32
_DEPTH_MAX = (1 << _DEPTH_BITS) - 1
_EMPTY_KEY = (1 << 63) - 1          # i64 max: no sphere at this pixel
_VIEWS = ("perspective", "side")
_SHOW = ("fluid", "wall")


def _vec3(name, v):
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.size != 3 or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite 3-vector (x, y, z), got {v!r}")
    return a


def _finite_number(name, v):
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {v!r}") from None
    if not math.isfinite(f):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return f


# --------------------------------------------------------------------------------------
@ti.data_oriented
class Renderer3D:
    """Headless 3D particle renderer producing (H, W, 3) uint8 RGB frames.

    Parameters
    ----------
    box_min, box_max : (x, y, z) world box in metres to frame. The plot area is the tight
        bounding rectangle of the box's 8 projected corners (side view: the x-y rectangle),
        ``width_px`` wide; its height follows from that rectangle's aspect. Pass a box a
        little larger than the tank for a margin (particles centred on the box faces would
        otherwise be cut in half at the image edge).
    view : ``"perspective"`` (pinhole camera, see below) or ``"side"`` (orthographic, x to
        the right, y up, looking along -z, camera at +z: nearer = larger z).
    vmin, vmax : colour scale of the fluid value (``vmax > vmin``); values outside (and
        +-inf) are clipped to the ends of the colormap, NaN maps to the low end.
    label : unit written after the max label of the colour bar (e.g. ``"Pa"``, ``"m/s"``;
        ``""`` for none).
    particle_radius : sphere radius in metres (typically ``0.5 * l0``). A pixel is covered
        when its centre lies within the projected disc; the pixel holding the projected
        centre is always covered, so far particles never vanish.
    max_particles : capacity of the internal Taichi fields (``render`` raises ValueError
        for more particles).
    width_px : image width in pixels (>= 32).
    colormap : matplotlib colormap name (or Colormap instance), sampled once at 256 entries.
    azimuth_deg : perspective camera direction around the vertical axis, measured from the
        +z axis (front) towards +x (right); default 35 (front-right).
    elevation_deg : perspective camera angle above the horizontal, in (-89, 89]; default 25.
    distance_factor : camera distance from the box centre in units of the distance at which
        the box's bounding sphere just fills the ``fov_deg`` cone (``R / sin(fov/2)``);
        default 1.0. The camera must end up outside the bounding sphere.
    fov_deg : full angle of the view cone in (1, 150); with ``distance_factor`` it sets the
        camera distance and so the strength of the perspective (smaller = farther camera,
        flatter picture); the framing itself always follows the projected box.
    cull_walls : drop the WALL particles on the near side of the tank (rule in the module
        docstring) so that the tank does not hide the water; default True.
    tank_min, tank_max : the inner tank box whose faces decide the culling; default
        ``box_min``/``box_max``. For the tank of the 3D cases pass (0, 0, 0) and
        (0.4, 0.4, 0.1) when the framing box has a margin.
    """

    BACKGROUND_RGB = (255, 255, 255)
    WALL_RGB = (200, 200, 200)
    DAM_RGB = (190, 105, 35)
    TEXT_RGB = (0, 0, 0)
    LUT_SIZE = 256
    #: light direction in camera space (x right, y up, z towards the viewer), unit length
    LIGHT_DIR = tuple(float(c) for c in np.array([-0.35, 0.5, 0.8]) / np.linalg.norm([-0.35, 0.5, 0.8]))
    AMBIENT = 0.35
    #: shading factor where the sphere faces the camera (normal (0, 0, 1))
    CENTRE_SHADE = AMBIENT + (1.0 - AMBIENT) * LIGHT_DIR[2]

    # palette codes beyond the colormap entries 0..255
    _C_WALL, _C_DAM = 256, 257

    def __init__(self, box_min, box_max, view, vmin, vmax, label, particle_radius,
                 max_particles, width_px=800, colormap=PRESSURE_COLORMAP, azimuth_deg=35.0,
                 elevation_deg=25.0, distance_factor=1.0, fov_deg=30.0, cull_walls=True,
                 tank_min=None, tank_max=None):
        bmin, bmax = _vec3("box_min", box_min), _vec3("box_max", box_max)
        if not np.all(bmax > bmin):
            raise ValueError(f"box_max must exceed box_min on every axis, got {bmin} .. {bmax}")
        if view not in _VIEWS:
            raise ValueError(f"view must be one of {_VIEWS}, got {view!r}")
        vmin, vmax = _finite_number("vmin", vmin), _finite_number("vmax", vmax)
        if not vmax > vmin:
            raise ValueError(f"need vmax > vmin for the colour scale, got {vmin}, {vmax}")
        if not isinstance(label, str):
            raise ValueError(f"label must be a string, got {label!r}")
        r = _finite_number("particle_radius", particle_radius)
        if not r > 0:
            raise ValueError(f"particle_radius must be > 0, got {particle_radius}")
        if int(max_particles) != max_particles or not 1 <= int(max_particles) < 2 ** 31:
            raise ValueError(f"max_particles must be an integer in [1, 2^31), got {max_particles}")
        if int(width_px) != width_px or int(width_px) < 32:
            raise ValueError(f"width_px must be an integer >= 32, got {width_px}")
        az = _finite_number("azimuth_deg", azimuth_deg)
        el = _finite_number("elevation_deg", elevation_deg)
        if not -89.0 < el <= 89.0:
            raise ValueError(f"elevation_deg must lie in (-89, 89], got {elevation_deg}")
        fov = _finite_number("fov_deg", fov_deg)
        if not 1.0 < fov < 150.0:
            raise ValueError(f"fov_deg must lie in (1, 150), got {fov_deg}")
        dist_f = _finite_number("distance_factor", distance_factor)
        if not dist_f > 0:
            raise ValueError(f"distance_factor must be > 0, got {distance_factor}")
        tmin = bmin if tank_min is None else _vec3("tank_min", tank_min)
        tmax = bmax if tank_max is None else _vec3("tank_max", tank_max)
        if not np.all(tmax >= tmin):
            raise ValueError(f"tank_max must not be below tank_min, got {tmin} .. {tmax}")
        try:
            cmap = _as_colormap(colormap)
        except (KeyError, ValueError) as e:
            raise ValueError(f"unknown colormap {colormap!r}") from e

        self.box_min, self.box_max = tuple(map(float, bmin)), tuple(map(float, bmax))
        self.tank_min, self.tank_max = tuple(map(float, tmin)), tuple(map(float, tmax))
        self.view = view
        self.vmin, self.vmax, self.label = vmin, vmax, label
        self.particle_radius = r
        self.max_particles = int(max_particles)
        self.width = int(width_px)
        self.cull_walls = bool(cull_walls)
        self.azimuth_deg, self.elevation_deg = az, el
        self.fov_deg, self.distance_factor = fov, dist_f

        # ---- camera ----
        centre = 0.5 * (bmin + bmax)
        if view == "perspective":
            a, e = math.radians(az), math.radians(el)
            back = np.array([math.sin(a) * math.cos(e), math.sin(e), math.cos(a) * math.cos(e)])
            R = 0.5 * float(np.linalg.norm(bmax - bmin))
            dist = dist_f * R / math.sin(math.radians(fov) / 2)
            if not dist > R * (1 + 1e-9):
                raise ValueError(f"distance_factor={distance_factor} puts the camera inside the "
                                 f"box's bounding sphere (distance {dist:.4g} m <= radius {R:.4g} m)")
            self.camera_position = tuple(map(float, centre + dist * back))
            fwd = -back
            right = np.cross(fwd, [0.0, 1.0, 0.0])
            right /= np.linalg.norm(right)
            up = np.cross(right, fwd)
            self._rot = np.stack([right, up, fwd])       # rows: camera x, y, depth axes
            self._cam = centre + dist * back
            self.camera_forward = tuple(map(float, fwd))
        else:
            self.camera_position = (float(centre[0]), float(centre[1]), math.inf)
            self.camera_forward = (0.0, 0.0, -1.0)
            self._rot = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]])
            self._cam = None

        # ---- framing: tight rectangle of the projected box corners ----
        corners = np.array([[bmin[0] if i & 1 == 0 else bmax[0],
                             bmin[1] if i & 2 == 0 else bmax[1],
                             bmin[2] if i & 4 == 0 else bmax[2]] for i in range(8)])
        u, v, _ = self._image_plane(corners)
        self._u0, self._v1 = float(u.min()), float(v.max())
        self.px_per_unit = self.width / float(u.max() - u.min())   # side view: px per metre
        ph = int(round(float(v.max() - v.min()) * self.px_per_unit))
        if ph > 8 * self.width:
            raise ValueError(f"the projected box is too tall for its width ({ph} px for "
                             f"{self.width} px); frame a wider box or change the view")
        self.plot_height = max(1, ph)

        # ---- wall culling (near-side faces) ----
        cam_pos = np.array(self.camera_position)
        self._cull = []        # (axis, sign): sign +1 drops x[a] > tank_max[a], -1 x[a] < tank_min[a]
        for ax in range(3):
            if cam_pos[ax] > tmax[ax]:
                self._cull.append((ax, +1))
            elif cam_pos[ax] < tmin[ax]:
                self._cull.append((ax, -1))

        # ---- colours ----
        self.colormap_name = getattr(cmap, "name", str(colormap))
        lut = cmap.resampled(self.LUT_SIZE)(np.arange(self.LUT_SIZE), bytes=True)
        self.lut = np.ascontiguousarray(lut[:, :3], dtype=np.uint8)
        palette = np.zeros((self._C_DAM + 1, 3), dtype=np.float32)
        palette[:self.LUT_SIZE] = self.lut
        palette[self._C_WALL] = self.WALL_RGB
        palette[self._C_DAM] = self.DAM_RGB

        # ---- Taichi fields ----
        n = self.max_particles
        self._palette = ti.Vector.field(3, dtype=ti.f32, shape=palette.shape[0])
        self._palette.from_numpy(palette)
        self._pos = ti.Vector.field(2, dtype=ti.f32, shape=n)   # (col, row) pixels, rows down
        self._rad = ti.field(ti.f32, shape=n)                   # disc radius in pixels
        self._dep = ti.field(ti.f32, shape=n)                   # centre depth - frame near, m
        self._code = ti.field(ti.i32, shape=n)                  # palette index per rank
        self._zbuf = ti.field(ti.i64, shape=(self.plot_height, self.width))
        self._img = ti.field(ti.u8, shape=(self.plot_height, self.width, 3))
        self._rank_to_index = np.zeros(0, dtype=np.int64)

        (self._band, self.font_scale, self.min_label, self.max_label, anchor,
         bar) = make_band(self.width, self.lut, vmin, vmax, label, self.BACKGROUND_RGB,
                           self.TEXT_RGB)
        self.band_height = self._band.shape[0]
        self.height = self.plot_height + self.band_height
        self._time_anchor = (anchor[0], anchor[1], self.plot_height + anchor[2])
        self._bar_box = (self.plot_height + bar[0],) + bar[1:]

    # ------------------------------------------------------------------ projection (host)
    @property
    def extent(self):
        """The picture's plot area in image-plane units (metres for the orthographic side view):
        (left, right, bottom, top), as matplotlib's imshow takes it."""
        right = self._u0 + self.width / self.px_per_unit
        bottom = self._v1 - self.plot_height / self.px_per_unit
        return (self._u0, right, bottom, self._v1)

    def _image_plane(self, x):
        """Image-plane coordinates (u, v, depth) of world points x (N, 3): perspective
        u, v = focal-1 projection, depth = distance along the view axis; side view u, v =
        x, y in metres, depth = -z."""
        if self._cam is None:
            return x[:, 0].copy(), x[:, 1].copy(), -x[:, 2]
        c = (x - self._cam) @ self._rot.T
        with np.errstate(divide="ignore", invalid="ignore"):
            return c[:, 0] / c[:, 2], c[:, 1] / c[:, 2], c[:, 2]

    def project(self, x):
        """Project world points x (N, 3) to (col, row, depth, radius_px) arrays: continuous
        pixel coordinates of the centre in the plot area (col right, row down from the top
        edge; the pixel is ``floor`` of them), view depth (perspective: metres along the view
        axis from the camera; side: ``-z``) and the sphere's pixel radius."""
        x = np.asarray(x, dtype=np.float64).reshape(-1, 3)
        u, v, d = self._image_plane(x)
        s = self.px_per_unit
        col = (u - self._u0) * s
        row = (self._v1 - v) * s
        if self._cam is None:
            rad = np.full(len(x), self.particle_radius * s)
        else:
            with np.errstate(divide="ignore", invalid="ignore"):
                rad = self.particle_radius * s / d
        return col, row, d, rad

    def world_to_pixel(self, p):
        """(row, col) of the plot-area pixel holding the projected centre of world point
        p = (x, y, z) (may lie outside the image)."""
        col, row, _, _ = self.project(np.asarray(p, dtype=np.float64).reshape(1, 3))
        return int(np.floor(row[0])), int(np.floor(col[0]))

    # ------------------------------------------------------------------ Taichi kernels
    @ti.kernel
    def _load(self, pos: ti.types.ndarray(), rad: ti.types.ndarray(), dep: ti.types.ndarray(),
              code: ti.types.ndarray(), m: ti.i32):
        for i in range(m):
            self._pos[i] = ti.Vector([pos[i, 0], pos[i, 1]])
            self._rad[i] = rad[i]
            self._dep[i] = dep[i]
            self._code[i] = code[i]

    @ti.kernel
    def _clear(self):
        for r, c in self._zbuf:
            self._zbuf[r, c] = ti.i64(_EMPTY_KEY)

    @ti.kernel
    def _splat(self, m: ti.i32, radius_m: ti.f32, dscale: ti.f32):
        h, w = self._zbuf.shape[0], self._zbuf.shape[1]
        half = ti.cast(0.5, ti.f32)
        one = ti.cast(1.0, ti.f32)
        zero = ti.cast(0.0, ti.f32)
        dmax = ti.cast(_DEPTH_MAX, ti.f32)
        for i in range(m):
            px = self._pos[i][0]
            py = self._pos[i][1]
            R = self._rad[i]
            inv_r2 = one / (R * R)
            cc, rc, c0, c1, r0, r1 = disc_bounds(px, py, R, h, w)
            for r in range(r0, r1 + 1):
                dy = ti.cast(r, ti.f32) + half - py
                for c in range(c0, c1 + 1):
                    dx = ti.cast(c, ti.f32) + half - px
                    q2 = (dx * dx + dy * dy) * inv_r2
                    if q2 <= one or (r == rc and c == cc):
                        # depth of this sphere's front surface at this pixel
                        hgt = radius_m * ti.sqrt(ti.max(zero, one - q2))
                        dq = ti.min(dmax, ti.max(zero, (self._dep[i] - hgt) * dscale))
                        key = (ti.cast(dq, ti.i64) << _RANK_BITS) | ti.cast(i, ti.i64)
                        ti.atomic_min(self._zbuf[r, c], key)

    @ti.kernel
    def _shade(self, lx: ti.f32, ly: ti.f32, lz: ti.f32, ambient: ti.f32):
        half = ti.cast(0.5, ti.f32)
        one = ti.cast(1.0, ti.f32)
        zero = ti.cast(0.0, ti.f32)
        for r, c in self._zbuf:
            key = self._zbuf[r, c]
            rgb = ti.Vector([255.0, 255.0, 255.0], dt=ti.f32)
            if key != ti.i64(_EMPTY_KEY):
                i = ti.cast(key & ti.i64((1 << _RANK_BITS) - 1), ti.i32)
                R = self._rad[i]
                nx = (ti.cast(c, ti.f32) + half - self._pos[i][0]) / R
                ny = -(ti.cast(r, ti.f32) + half - self._pos[i][1]) / R  # image rows go down
                q2 = nx * nx + ny * ny
                if q2 > one:  # the always-covered centre pixel of a sub-pixel sphere
                    s = one / ti.sqrt(q2)
                    nx *= s
                    ny *= s
                    q2 = one
                nz = ti.sqrt(ti.max(zero, one - q2))
                lam = ti.max(zero, nx * lx + ny * ly + nz * lz)
                f = ambient + (one - ambient) * lam
                rgb = self._palette[self._code[i]] * f
            for ch in ti.static(range(3)):
                self._img[r, c, ch] = ti.cast(ti.min(ti.cast(255.0, ti.f32), rgb[ch] + half), ti.u8)

    # ------------------------------------------------------------------ public API
    def render(self, x, kind, value, active, t, is_dam=None, show=("fluid", "wall")) -> np.ndarray:
        """Render one frame; returns a new (H, W, 3) uint8 RGB array.

        x: (N, 3) positions in metres; kind: (N,) ints 0 FLUID / 1 WALL / 2 DUMMY; value:
        (N,) the quantity that colours the fluid (pressure, speed, ...) on the ``vmin ..
        vmax`` scale; active: (N,) bool or None (None = all); t: simulated time in s, written
        in the band; is_dam: (N,) bool or None, particles of the dam plate (drawn in
        ``DAM_RGB``, treated as walls); show: the categories to draw, a subset of
        ("fluid", "wall"). DUMMY particles, inactive ones and ones with a non-finite position
        are never drawn; with ``cull_walls`` the near walls are left out. The nearest sphere
        surface wins per pixel; the image does not depend on the particles' order.
        """
        x, kind, value, is_dam, active = particle_arrays(x, (3,), self.max_particles, kind, value, "value",
                                                         is_dam, active)
        n = x.shape[0]
        if isinstance(show, str):
            show = (show,)
        show = tuple(show)
        bad = [s for s in show if s not in _SHOW]
        if bad:
            raise ValueError(f"show entries must be from {_SHOW}, got {bad}")
        t = _finite_number("t", t)

        # ---- selection ----
        wall_like = (kind == WALL) | (is_dam & (kind != DUMMY))
        keep = active & (kind != DUMMY) & np.all(np.isfinite(x), axis=1)
        if "fluid" not in show:
            keep &= wall_like
        if "wall" not in show:
            keep &= ~wall_like
        if self.cull_walls and self._cull:
            near = np.zeros(n, dtype=bool)
            for ax, sign in self._cull:
                near |= (x[:, ax] > self.tank_max[ax]) if sign > 0 else (x[:, ax] < self.tank_min[ax])
            keep &= ~(wall_like & near)
        idx = np.flatnonzero(keep)
        col, row, dep, rad = self.project(x[idx])
        r_m = self.particle_radius
        with np.errstate(invalid="ignore"):
            vis = np.isfinite(col) & np.isfinite(row) & np.isfinite(rad) \
                & (col + rad >= 0) & (col - rad <= self.width) \
                & (row + rad >= 0) & (row - rad <= self.plot_height)
            if self._cam is not None:
                vis &= dep > r_m      # entirely in front of the camera
        idx, col, row, dep, rad = idx[vis], col[vis], row[vis], dep[vis], rad[vis]

        # ---- colour codes and canonical (order-independent) ranks ----
        vn = (value[idx] - self.vmin) / (self.vmax - self.vmin)
        vn = np.clip(np.nan_to_num(vn, nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0)
        code = np.minimum((vn * self.LUT_SIZE).astype(np.int32), self.LUT_SIZE - 1)
        code[kind[idx] == WALL] = self._C_WALL
        code[is_dam[idx] & (kind[idx] != DUMMY)] = self._C_DAM
        xs = x[idx]
        rank = np.lexsort((code, xs[:, 2], xs[:, 1], xs[:, 0]))
        idx, col, row, dep, rad, code = (idx[rank], col[rank], row[rank], dep[rank],
                                         rad[rank], code[rank])
        self._rank_to_index = idx
        m = int(idx.size)

        self._clear()
        if m:
            near = float(dep.min()) - r_m
            span = float(dep.max()) + r_m - near
            dscale = _DEPTH_MAX / span
            self._load(np.ascontiguousarray(np.c_[col, row], dtype=np.float32),
                       np.ascontiguousarray(rad, dtype=np.float32),
                       np.ascontiguousarray(dep - near, dtype=np.float32),
                       np.ascontiguousarray(code, dtype=np.int32), m)
            self._splat(m, r_m, dscale)
        lx, ly, lz = self.LIGHT_DIR
        self._shade(lx, ly, lz, self.AMBIENT)

        out = np.empty((self.height, self.width, 3), dtype=np.uint8)
        out[:self.plot_height] = self._img.to_numpy()
        out[self.plot_height:] = self._band
        self._draw_time(out, t)
        return out

    def index_image(self) -> np.ndarray:
        """(plot_height, W) int64 array of the input index of the particle visible at each
        pixel of the last rendered frame, -1 where the background shows."""
        key = self._zbuf.to_numpy()
        out = np.full(key.shape, -1, dtype=np.int64)
        hit = key != _EMPTY_KEY
        out[hit] = self._rank_to_index[key[hit] & ((1 << _RANK_BITS) - 1)]
        return out

    def _draw_time(self, img, t):
        draw_time(img, t, self._time_anchor, self.font_scale, self.TEXT_RGB)

    def save_png(self, path, x, kind, value, active, t, is_dam=None,
                 show=("fluid", "wall")) -> None:
        """Render a frame (arguments as :meth:`render`) and write it to ``path`` as an RGB
        PNG, atomically: parent folders are created, the image goes to a temporary file in
        the same folder that then replaces ``path``."""
        from PIL import Image

        img = self.render(x, kind, value, active, t, is_dam=is_dam, show=show)
        path = os.fspath(path)
        parent = os.path.dirname(path)
        if parent:
            os.makedirs(parent, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".png", dir=parent or ".")
        try:
            with os.fdopen(fd, "wb") as f:
                Image.fromarray(img).save(f, format="PNG")
            os.replace(tmp, path)
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise


def tank_renderer(case, max_particles, view="perspective", vmin=None, vmax=None, label="Pa", width_px=None):
    """A :class:`Renderer3D` framing the case's tank (inner box plus its wall layers), walls
    on the camera's side culled; colour scale from ``output.pressure_min/max`` unless given."""
    lo, hi = case.tank_box()
    d = case.domain
    m = case.wall_thickness + d.l0
    o = case.output
    return Renderer3D(box_min=tuple(a - m for a in lo), box_max=tuple(a + m for a in hi), view=view,
                      vmin=o.pressure_min if vmin is None else vmin, vmax=o.pressure_max if vmax is None else vmax,
                      label=label, particle_radius=0.6 * d.l0, max_particles=max_particles,
                      width_px=o.image_width if width_px is None else width_px,
                      tank_min=tuple(lo), tank_max=tuple(hi))

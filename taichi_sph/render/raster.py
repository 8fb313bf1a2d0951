"""Offscreen particle rasteriser: particles in numpy; text, colour bar and axes with Pillow.

:class:`FrameRenderer` turns one SPH state (a dict of per-particle arrays keyed as a frame of run.h5) into an
RGB uint8 image (height, width, 3). Each particle is an anti-aliased disc of its true size (diameter dp, at
least 1.5 px) coloured by a field of :mod:`taichi_sph.fields`; walls (kind 1) are grey. A pixel takes the
coverage clip(r + 1/2 - d, 0, 1) of every disc (d: distance of its centre from the disc's, r: the radius, in
pixels); coverages are summed (clamped to 1) and the colours averaged with them as weights over the
background: order independent, vectorised with np.bincount, no loop over particles. Around the plot: x and
z axes in metres, the time stamp, the field's label and unit, a colour bar (a legend for ``kind``), placed
so that nothing overlaps (a tick label that would is left out); :attr:`FrameRenderer.boxes` lists them.
Optionally a line over the particles: the free surface z_s(x) of the along-channel output (``surface``).
Axis 0 of ``position`` is x (right), the last axis z (up); image row 0 is the top (see world_to_pixel).

A 3D frame (axes x, y, z; y spanwise) is seen from the side, in the x-z plane: either a slice, the particles
with Y - dp/2 <= y < Y + dp/2 (one particle layer; by default the layer nearest mid-span, see
:func:`default_slice_y`), or a projection of every particle along y, seen from the y_min side: layers of
one lattice layer (about dp) drawn far to near, so the particles nearest the viewer hide those behind them. The wall
particles outside the span (the side walls y_min, y_max) are left out of a projection: they would hide
everything else.
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .. import fields
from ..fields import MissingFieldError
from .colormaps import apply_colormap, get_colormap

__all__ = ["FIELDS", "FrameRenderer", "MissingFieldError", "auto_limits", "complete_limits", "field_values",
           "nice_ticks", "format_ticks", "parse_size", "rasterize_discs", "required_datasets", "default_slice_y",
           "layer_spacing"]

#: The colour fields (every scalar field of the registry).
FIELDS = {name: fields.FIELDS[name] for name in fields.RENDER_FIELDS}
MIN_RADIUS_PX = 0.75  # smallest disc radius drawn, so tiny particles stay visible
BACKGROUND, PANEL, TEXT = (14, 14, 18), (34, 34, 40), (232, 232, 232)
WALL, FLUID, OUTLINE = (128, 128, 128), (58, 118, 222), (110, 110, 120)
SURFACE = (255, 64, 160)  # the free-surface line: a colour none of the colour maps uses


def required_datasets(field: str) -> tuple[str, ...]:
    """The frame datasets (besides ``position``) the colour field needs."""
    return fields.get(field, fields.RENDER_FIELDS).datasets


def field_values(frame: Mapping[str, np.ndarray], field: str, rho0: float = 1000.0) -> np.ndarray:
    """Per-particle values of the colour ``field`` (float64, SI units); MissingFieldError naming the dataset."""
    fields.get(field, fields.RENDER_FIELDS)
    return np.asarray(fields.values(frame, field, rho0), dtype=np.float64).reshape(-1)


def _kind(frame: Mapping[str, np.ndarray]) -> np.ndarray:
    return np.asarray(frame["kind"]).reshape(-1) if "kind" in frame else np.zeros(len(frame["position"]), np.int8)


def auto_limits(values, signed: bool, lo_pct: float = 2.0, hi_pct: float = 98.0) -> tuple[float, float]:
    """The ``lo_pct``..``hi_pct`` percentiles of the finite ``values``, symmetric about 0 for ``signed``
    fields; a degenerate range is widened so that vmin < vmax (a non-negative field staying >= 0)."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return (-1.0, 1.0) if signed else (0.0, 1.0)
    lo, hi = (float(x) for x in np.percentile(v, [lo_pct, hi_pct]))
    if signed:
        m = max(abs(lo), abs(hi)) or float(np.max(np.abs(v))) or 1.0
        return -m, m
    if hi <= lo:
        lo, hi = float(v.min()), float(v.max())
    if hi <= lo:  # one value: a range around it, not below 0 for a non-negative field
        d = 0.5 * abs(lo) or 0.5
        lo, hi = (0.0, 2 * d) if lo - d < 0.0 <= float(v.min()) else (lo - d, hi + d)
    return lo, hi


def complete_limits(vmin, vmax, auto: tuple[float, float]) -> tuple[float, float]:
    """Fill missing limits from ``auto`` and make sure vmin < vmax."""
    lo, hi = float(auto[0] if vmin is None else vmin), float(auto[1] if vmax is None else vmax)
    if hi <= lo and vmin is None:
        lo = hi - (abs(hi) or 1.0)
    elif hi <= lo:
        hi = lo + (abs(lo) or 1.0)
    return lo, hi


def rasterize_discs(u, v, radius: float, colors, width: int, height: int, background=BACKGROUND,
                    max_chunk: int = 4_000_000, depth=None, layer: float | None = None) -> np.ndarray:
    """Anti-aliased filled discs into a new ``(height, width, 3)`` uint8 image. ``u``, ``v``: centres in
    pixels (column, row; pixel (i, j) has its centre at (i + 0.5, j + 0.5)); ``radius`` in pixels (at least
    MIN_RADIUS_PX); ``colors`` (N, 3) in 0..255. Chunks of at most ``max_chunk`` pixel samples.

    ``depth`` (N,) and ``layer`` > 0 (the same unit): the discs are sorted into layers floor(depth / layer)
    and the layers drawn far to near, the deepest first, each over the image so far (coverage 1 hides what
    lies behind): within a layer the discs blend order independently as above."""
    width, height = int(width), int(height)
    image = np.broadcast_to(np.asarray(background, dtype=np.float32).reshape(1, 3), (width * height, 3))
    u = np.asarray(u, dtype=np.float64).reshape(-1)
    v = np.asarray(v, dtype=np.float64).reshape(-1)
    col = np.asarray(colors, dtype=np.float32).reshape(-1, 3)
    if depth is None:
        image = _over(image, *_coverage(u, v, radius, col, width, height, max_chunk))
    else:
        if not (layer is not None and layer > 0):
            raise ValueError("rasterize_discs: depth needs a layer thickness > 0")
        depth = np.asarray(depth, dtype=np.float64).reshape(-1)
        keep = np.isfinite(depth)
        u, v, col, which = u[keep], v[keep], col[keep], np.floor(depth[keep] / float(layer)).astype(np.int64)
        order = np.argsort(-which, kind="stable")  # the farthest layer first
        u, v, col, which = u[order], v[order], col[order], which[order]
        starts = np.flatnonzero(np.r_[True, which[1:] != which[:-1]]) if which.size else np.zeros(0, np.int64)
        for a, b in zip(starts, np.r_[starts[1:], which.size].astype(np.int64)):
            image = _over(image, *_coverage(u[a:b], v[a:b], radius, col[a:b], width, height, max_chunk))
    return np.clip(np.rint(image), 0, 255).astype(np.uint8).reshape(height, width, 3)


def _coverage(u, v, radius, col, width, height, max_chunk):
    """Per pixel (row-major): the summed coverage of the discs and their coverage-weighted colour sums (3, npix)."""
    npix = width * height
    reach = max(float(radius), MIN_RADIUS_PX) + 0.5  # coverage is 0 beyond this distance
    keep = np.isfinite(u) & np.isfinite(v) & (u > -reach) & (u < width + reach) & (v > -reach) & (v < height + reach)
    if not keep.all():
        u, v, col = u[keep], v[keep], col[keep]
    acc_a = np.zeros(npix, dtype=np.float64)
    acc_c = np.zeros((3, npix), dtype=np.float64)
    k = max(1, int(math.ceil(2.0 * reach)))  # pixels per box side
    off = np.arange(k, dtype=np.int32)
    step = max(1, max_chunk // (k * k))
    for s in range(0, u.size, step):
        uu, vv, cc = u[s:s + step], v[s:s + step], col[s:s + step]
        ix = (np.floor(uu - reach - 0.5) + 1).astype(np.int32)[:, None] + off  # (m, k) columns in reach
        iy = (np.floor(vv - reach - 0.5) + 1).astype(np.int32)[:, None] + off
        dx = (ix + np.float32(0.5)) - uu[:, None].astype(np.float32)
        dy = (iy + np.float32(0.5)) - vv[:, None].astype(np.float32)
        cov = np.clip(np.float32(reach) - np.sqrt(dy[:, :, None] ** 2 + dx[:, None, :] ** 2), 0.0, 1.0)
        okx, oky = (ix >= 0) & (ix < width), (iy >= 0) & (iy < height)
        if not (okx.all() and oky.all()):
            cov *= oky[:, :, None] & okx[:, None, :]
            ix, iy = np.clip(ix, 0, width - 1), np.clip(iy, 0, height - 1)
        lin = (iy[:, :, None] * width + ix[:, None, :]).reshape(-1)
        acc_a += np.bincount(lin, weights=cov.reshape(-1), minlength=npix)
        for c in range(3):
            acc_c[c] += np.bincount(lin, weights=(cov * cc[:, c, None, None]).reshape(-1), minlength=npix)
    return acc_a, acc_c


def _over(image, acc_a, acc_c) -> np.ndarray:
    """The (npix, 3) float32 ``image`` with the discs of one :func:`_coverage` over it: the discs' mean colour
    with their summed coverage (clamped to 1) as its weight."""
    alpha = np.minimum(acc_a, 1.0).astype(np.float32)
    inv = (1.0 / np.maximum(acc_a, 1e-12)).astype(np.float32)
    out = np.empty((alpha.size, 3), dtype=np.float32)
    for c in range(3):
        out[:, c] = image[:, c] + alpha * (acc_c[c].astype(np.float32) * inv - image[:, c])
    return out


def nice_ticks(vmin: float, vmax: float, n: int = 5) -> np.ndarray:
    """About ``n`` round values (steps of 1, 2, 2.5 or 5 x 10^k) inside [vmin, vmax], at least two."""
    span = float(vmax) - float(vmin)
    if not np.isfinite(span) or span <= 0:
        return np.array([vmin])
    raw = span / max(n - 1, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = next((f * mag for f in (1.0, 2.0, 2.5, 5.0) if f * mag >= raw * 0.999), 10.0 * mag)
    ticks = np.arange(math.ceil(vmin / step - 1e-9), math.floor(vmax / step + 1e-9) + 1) * step
    ticks[np.abs(ticks) < step * 1e-9] = 0.0
    return nice_ticks(vmin, vmax, n + 1) if ticks.size < 2 and n < 40 else ticks


def format_ticks(ticks, vmin: float, vmax: float) -> tuple[list[str], int]:
    """Labels of ``ticks`` and the power of ten ``e`` they are shown in (value / 10^e), factored out when the
    largest magnitude is >= 1e4 or < 1e-2."""
    big = max(abs(vmin), abs(vmax))
    exp = int(math.floor(math.log10(big))) if big > 0 and (big >= 1e4 or big < 1e-2) else 0
    t = np.asarray(ticks, dtype=np.float64) / 10.0 ** exp
    step = float(np.min(np.diff(t))) if t.size > 1 else 1.0
    dec = 0
    while dec < 6 and abs(round(step * 10 ** dec) - step * 10 ** dec) > 1e-6 * max(1.0, step * 10 ** dec):
        dec += 1
    labels = [f"{x:.{dec}f}" for x in t]
    return ["0" if s.lstrip("-").strip("0.") == "" else s for s in labels], exp


def _bracket(label: str, unit: str, exp: int) -> str:
    scale = f"1e{exp}" if exp else ""
    inside = " ".join(x for x in (scale, "" if unit == "-" and scale else unit) if x)
    return f"{label} [{inside}]"


def _font(size: int):
    try:
        return ImageFont.load_default(size=size)  # a scalable font, Pillow >= 10.1
    except TypeError:
        return ImageFont.load_default()  # older Pillow: its fixed bitmap font


def _overlaps(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def parse_size(size) -> tuple[int, int | None]:
    """(width, height or None: fitted) from "1280x400", "1280", 1280 or (1280, 400); each side 16..16384 px."""
    bad = f"bad size {size!r} (expected WIDTHxHEIGHT, e.g. 1280x400, or WIDTH; each side 16..16384 pixels)"
    try:
        if isinstance(size, str):
            parts = size.strip().lower().replace("×", "x").split("x")
            size = (parts[0], parts[1] or None) if len(parts) == 2 else (parts[0], None) if len(parts) == 1 else ()
        w, h = (int(size), None) if np.isscalar(size) else size
        w, h = int(w), (None if h in (None, 0) else int(h))
    except (TypeError, ValueError):
        raise ValueError(bad) from None
    if not 16 <= w <= 16384 or (h is not None and not 16 <= h <= 16384):
        raise ValueError(bad)
    return w, h


def layer_spacing(lower: float, upper: float, dp: float) -> float:
    """The spacing [m] of the particle layers along y over the span [lower, upper]: the lattice puts
    n = round(span/dp) layers at lower + (j + 1/2) span/n (scenes.py)."""
    return (upper - lower) / max(1, int(round((upper - lower) / dp)))


def default_slice_y(lower: float, upper: float, dp: float) -> float:
    """The y [m] of the particle layer nearest mid-span of [lower, upper] (see :func:`layer_spacing`), so that
    the slice's edges, dp/2 either side, fall between two layers. Mid-span itself lies between two layers when
    their number is even, and a slab there would cut both in half."""
    dy = layer_spacing(lower, upper, dp)
    return float(lower + (round((upper - lower) / dy) // 2 + 0.5) * dy)


class FrameRenderer:
    """Render SPH particle frames to RGB images. field: a colour field of :data:`FIELDS`. size: (width, height) in pixels; height None fits the window's
    aspect ratio (rounded up to even), otherwise the window is letterboxed. window: (xmin, xmax, zmin, zmax)
    in metres; None: the domain, on non-periodic axes widened to the wall particles of the first frame.
    vmin, vmax: fixed colour limits (field units); None: per frame, the 2nd..98th percentile of the fluid,
    symmetric about 0 for signed fields. dp: particle spacing [m] (the disc diameter); rho0 [kg/m^3] for the
    density error; domain_lower, domain_upper [m]; periodic: 1 per periodic axis; periodic_copies: draw the
    wrap-around copies of the particles within kernel_radius (default 3 dp) of a periodic boundary.
    font_size in pixels (default from the image size); colorbar, timestamp, axes: draw them; cmap overrides
    the field's map; background, panel_color, text_color, wall_color, fluid_color, surface_color (the line that
    ``render(..., surface=...)`` draws) are RGB tuples. 3D only (a 2D domain refuses them): slice_y, the y [m]
    of the slice drawn (default :func:`default_slice_y`), or projection=True for a projection along y (see the
    module's docstring); :attr:`view` is "slice" or "projection" (None in 2D). After a
    render, :attr:`limits` holds the colour limits used, :attr:`scale` the pixels per metre and :attr:`boxes`
    the (name, (x0, y0, x1, y1)) of every element drawn around the particles."""

    def __init__(self, field: str = "speed", size=(1280, 400), window: Sequence[float] | None = None,
                 vmin: float | None = None, vmax: float | None = None, *, dp: float, rho0: float = 1000.0,
                 domain_lower: Sequence[float], domain_upper: Sequence[float], periodic: Sequence[int] | None = None,
                 periodic_copies: bool = False, kernel_radius: float | None = None, font_size: int | None = None,
                 colorbar: bool = True, timestamp: bool = True, axes: bool = True, cmap=None,
                 background=BACKGROUND, panel_color=PANEL, text_color=TEXT, wall_color=WALL, fluid_color=FLUID,
                 surface_color=SURFACE, slice_y: float | None = None, projection: bool = False):
        self.field, self.spec = field, fields.get(field, fields.RENDER_FIELDS)
        self.width, self.height = parse_size(size)
        self.dp, self.rho0 = float(dp), float(rho0)
        if not (self.dp > 0 and np.isfinite(self.dp)):
            raise ValueError(f"dp must be a positive length, got {dp!r}")
        self.domain_lower, self.domain_upper = (np.asarray(b, dtype=np.float64).reshape(-1) for b in (domain_lower, domain_upper))
        dim = self.domain_lower.size
        self.periodic = np.zeros(dim, bool) if periodic is None else np.asarray(periodic).reshape(-1) != 0
        if dim < 2 or self.domain_upper.size != dim or self.periodic.size != dim:
            raise ValueError("domain_lower, domain_upper and periodic need one entry per axis (at least 2)")
        self.axes, self.periodic_copies = (0, dim - 1), bool(periodic_copies)  # image x: axis 0, z: the last
        self.view, self.slice_y = self._view(dim, slice_y, bool(projection))
        # a projection's depth layers, one lattice layer each (centred on it)
        self._layer = layer_spacing(self.domain_lower[1], self.domain_upper[1], self.dp) if dim == 3 else None
        self.kernel_radius = 3.0 * self.dp if kernel_radius is None else float(kernel_radius)
        self.set_limits(vmin, vmax)
        if self.vmin is not None and self.vmax is not None and not self.vmin < self.vmax:
            raise ValueError(f"vmin ({vmin}) must be smaller than vmax ({vmax})")
        if window is not None:
            window = tuple(float(x) for x in window)
            if len(window) != 4 or not (window[0] < window[1] and window[2] < window[3]):
                raise ValueError("window must be (xmin, xmax, zmin, zmax) with xmin < xmax, zmin < zmax")
        self._window = window
        self.colorbar, self.timestamp, self.draw_axes = bool(colorbar), bool(timestamp), bool(axes)
        self.cmap = get_colormap(cmap if cmap is not None else ("coolwarm" if self.spec.signed else "viridis"))
        self.background, self.panel_color, self.text_color, self.wall_color, self.fluid_color, self.surface_color = (
            tuple(int(c) for c in rgb) for rgb in (background, panel_color, text_color, wall_color, fluid_color,
                                                   surface_color))
        ref_h = self.height or self.width / 3.0
        self.font_size = int(font_size) if font_size else int(np.clip(round(min(self.width, 3 * ref_h) / 75), 11, 48))
        self.font = _font(self.font_size)
        self.limits, self.boxes, self._layout, self._deco = None, [], None, None

    # ------------------------------------------------------------------ api
    window = property(lambda self: self._window, doc="The world window (xmin, xmax, zmin, zmax) [m]; None until fixed.")
    scale = property(lambda self: self._require_layout()["scale"], doc="Pixels per metre, once the layout is fixed.")
    plot_rect = property(lambda self: self._require_layout()["plot"], doc="(x0, y0, w, h) of the plot in the image.")

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the images in pixels."""
        return (self.width, self._layout["height"] if self._layout else (self.height or 0))

    def prepare(self, frame: Mapping[str, np.ndarray]) -> None:
        """Fix the window (if automatic) and the layout from ``frame``."""
        if self._layout is None:
            if self._window is None:
                self._window = self._auto_window(frame)
            self._layout = self._compute_layout(self.compute_limits(frame))

    def set_limits(self, vmin: float | None, vmax: float | None) -> None:
        """Fix (or with None release) the colour limits."""
        self.vmin, self.vmax = (None if v is None else float(v) for v in (vmin, vmax))

    def world_to_pixel(self, x, z) -> tuple[np.ndarray, np.ndarray]:
        """Image (column, row) as floats of world points (x, z) [m]; ``floor`` gives the pixel."""
        lay = self._require_layout()
        xmin, _, _, zmax = self._window
        u = lay["plot"][0] + (np.asarray(x, dtype=np.float64) - xmin) * lay["scale"]
        return u, lay["plot"][1] + (zmax - np.asarray(z, dtype=np.float64)) * lay["scale"]

    def compute_limits(self, frame: Mapping[str, np.ndarray]) -> tuple[float, float]:
        """The colour limits this renderer uses for ``frame``."""
        if self.field == "kind":
            return (0.0, 1.0)
        if self.vmin is not None and self.vmax is not None:
            return (self.vmin, self.vmax)
        vals, fluid = field_values(frame, self.field, self.rho0), _kind(frame) == 0
        return complete_limits(self.vmin, self.vmax, auto_limits(vals[fluid] if fluid.any() else vals, self.spec.signed))

    def particle_colors(self, frame: Mapping[str, np.ndarray]) -> np.ndarray:
        """(N, 3) uint8 colour of every particle; sets :attr:`limits`."""
        kind = _kind(frame)
        self.limits = self.compute_limits(frame)
        if self.field == "kind":
            col = np.tile(np.asarray(self.fluid_color, np.uint8), (len(kind), 1))
        else:
            col = apply_colormap(field_values(frame, self.field, self.rho0), *self.limits, self.cmap)
        col[kind == 1] = self.wall_color
        return col

    def render(self, frame: Mapping[str, np.ndarray], time: float | None = None, surface=None) -> np.ndarray:
        """``frame`` at ``time`` [s] as a new (height, width, 3) uint8 image; ``surface``: (x, z) arrays [m] of a
        line drawn over the particles (the free surface z_s(x); NaN points break it)."""
        self.prepare(frame)
        lay = self._layout
        col = self.particle_colors(frame)
        pos = np.asarray(frame["position"], dtype=np.float64)
        if pos.ndim != 2 or len(pos) != len(col):
            raise ValueError("frame['position'] must have shape (N, dim) matching the other arrays")
        if self.view is not None:
            drawn = self.visible(frame)
            pos, col = pos[drawn], col[drawn]
        x, z = pos[:, self.axes[0]], pos[:, self.axes[1]]
        depth = pos[:, 1] - self.domain_lower[1] if self.view == "projection" else None  # from the y_min side
        if self.periodic_copies:
            x, z, col, depth = self._periodic_images(x, z, col, depth)
        xmin, _, _, zmax = self._window
        (px, py, pw, ph), img = lay["plot"], self._decorations(self.limits).copy()
        img[py:py + ph, px:px + pw] = rasterize_discs((x - xmin) * lay["scale"], (zmax - z) * lay["scale"],
                                                      0.5 * self.dp * lay["scale"], col, pw, ph, self.background,
                                                      depth=depth, layer=self._layer)
        if surface is not None:
            img[py:py + ph, px:px + pw] = self._line(img[py:py + ph, px:px + pw], *surface)
        self.boxes = list(self._deco[2])
        if self.timestamp and time is not None and lay["time"] is not None:
            x0, y0, x1, y1 = lay["time"]  # drawn into its own strip only: it can never run into a neighbour
            patch = Image.fromarray(img[y0:y1, x0:x1])
            ImageDraw.Draw(patch).text((0, 0), self._stamp(f"{float(time):.3f}"), font=self.font, fill=self.text_color)
            img[y0:y1, x0:x1] = np.asarray(patch)
        return img

    __call__ = render

    @property
    def view_text(self) -> str:
        """What the picture shows of a 3D frame ("slice y = 0.07 m", "projection along y"); "" in 2D."""
        if self.view == "slice":
            return f"slice y = {self.slice_y:.4g} m"
        return "projection along y" if self.view == "projection" else ""

    def visible(self, frame: Mapping[str, np.ndarray]) -> np.ndarray:
        """Boolean mask of the particles of ``frame`` that a render draws: all in 2D; in 3D those of the slice
        (Y - dp/2 <= y < Y + dp/2, wrapped around a periodic y axis), or for a projection all but the wall
        particles outside the span (the side walls)."""
        y = np.asarray(frame["position"], dtype=np.float64)
        if self.view is None:
            return np.ones(len(y), bool)
        y = y[:, 1]
        lo, hi = self.domain_lower[1], self.domain_upper[1]
        if self.view == "projection":
            return (_kind(frame) != 1) | ((y >= lo) & (y < hi))
        offset = y - self.slice_y
        if self.periodic[1]:
            offset = np.mod(offset + 0.5 * (hi - lo), hi - lo) - 0.5 * (hi - lo)
        return (offset >= -0.5 * self.dp) & (offset < 0.5 * self.dp)

    # ------------------------------------------------------------- internals
    def _view(self, dim: int, slice_y, projection: bool) -> tuple[str | None, float | None]:
        """(view, slice y) from the constructor's options; ValueError for options the domain cannot take."""
        if dim != 3:
            if slice_y is not None or projection:
                raise ValueError(f"a slice or a projection needs a 3D domain (x, y, z); this one is {dim}D")
            return None, None
        if projection:
            if slice_y is not None:
                raise ValueError("choose a slice (slice_y) or a projection, not both")
            return "projection", None
        lo, hi = self.domain_lower[1], self.domain_upper[1]
        if slice_y is None:
            return "slice", default_slice_y(lo, hi, self.dp)
        y = float(slice_y)
        if not (np.isfinite(y) and lo <= y <= hi):
            raise ValueError(f"slice y = {slice_y} m lies outside the domain's span y = {lo:g} .. {hi:g} m")
        return "slice", y

    def _stamp(self, time_text: str) -> str:
        """The time stamp, with what a 3D picture shows after it."""
        return f"t = {time_text} s" + (f"   {self.view_text}" if self.view else "")

    def _require_layout(self) -> dict:
        if self._layout is None:
            raise RuntimeError("window not fixed yet: pass window=... or call prepare(frame)/render(frame)")
        return self._layout

    def _line(self, plot: np.ndarray, x, z) -> np.ndarray:
        """``plot`` (the plot area) with the polyline through (x, z) [m] drawn on it, 2 px wide (3 from 1920 px),
        broken at non-finite points and clipped to the plot."""
        xmin, _, _, zmax = self._window
        scale = self._layout["scale"]
        u, v = (np.asarray(x, float) - xmin) * scale, (zmax - np.asarray(z, float)) * scale
        patch = Image.fromarray(plot)
        draw = ImageDraw.Draw(patch)
        width = max(2, round(self.width / 640))
        finite = np.isfinite(u) & np.isfinite(v)
        for run in np.split(np.arange(u.size), np.flatnonzero(~finite)):
            run = run[finite[run]]
            if run.size >= 2:
                draw.line(list(zip(u[run].tolist(), v[run].tolist())), fill=self.surface_color, width=width)
        return np.asarray(patch)

    def _auto_window(self, frame) -> tuple[float, float, float, float]:
        lo, hi = self.domain_lower[list(self.axes)].copy(), self.domain_upper[list(self.axes)].copy()
        walls = np.asarray(frame["position"], dtype=np.float64)[_kind(frame) == 1]
        for k, ax in enumerate(self.axes):
            c = walls[np.isfinite(walls[:, ax]), ax]
            if not self.periodic[ax] and c.size:
                lo[k] = min(lo[k], float(c.min()) - 0.5 * self.dp)
                hi[k] = max(hi[k], float(c.max()) + 0.5 * self.dp)
        return (lo[0], hi[0], lo[1], hi[1])

    def _periodic_images(self, x, z, col, depth=None):
        coords = [x, z]
        for k, ax in enumerate(self.axes):
            if not self.periodic[ax]:
                continue
            lo, hi = self.domain_lower[ax], self.domain_upper[ax]
            c = coords[k]
            near_lo, near_hi = np.flatnonzero(c < lo + self.kernel_radius), np.flatnonzero(c > hi - self.kernel_radius)
            idx = np.concatenate([np.arange(c.size), near_lo, near_hi])
            shift = np.concatenate([np.zeros(c.size), np.full(near_lo.size, hi - lo), np.full(near_hi.size, lo - hi)])
            coords = [cc[idx] for cc in coords]
            coords[k] = coords[k] + shift
            col, depth = col[idx], (None if depth is None else depth[idx])
        return coords[0], coords[1], col, depth

    def _text_size(self, text: str) -> tuple[int, int]:
        box = self.font.getbbox(text)
        return int(math.ceil(box[2])), int(math.ceil(box[3]))

    def _widest(self, lo: float, hi: float) -> int:
        """The widest tick label of [lo, hi] for any tick count."""
        return max(self._text_size(t)[0] for n in range(2, 11) for t in format_ticks(nice_ticks(lo, hi, n), lo, hi)[0])

    def _compute_layout(self, limits) -> dict:
        """Margins from the font and the labels, then the largest plot of the window's aspect that fits."""
        fs, (xmin, xmax, zmin, zmax) = self.font_size, self._window
        pad = tick = max(3, fs // 3)
        line = self._text_size("0[]gy")[1]
        right_w = pad
        if self.colorbar and self.field == "kind":
            right_w = pad + line + pad + self._text_size("fluid")[0] + pad
        elif self.colorbar:
            ref = limits if limits[1] > limits[0] else (0.0, 1.0)
            right_w = pad + max(8, fs) + tick + 2 + max(self._widest(*ref), self._text_size("-0.00")[0]) + pad
        label = "particle kind" if self.field == "kind" else _bracket(self.spec.label, self.spec.unit, -10)
        label_w = self._text_size(label)[0] if self.colorbar else 0
        time_w = self._text_size(self._stamp("0000.000"))[0] if self.timestamp else 0
        for with_axes in ((True, False) if self.draw_axes else (False,)):
            left_w = pad + line + pad + self._widest(zmin, zmax) + tick + 3 if with_axes else pad
            bottom_h = tick + 2 + 2 * line + 2 * pad if with_axes else pad
            aw = self.width - left_w - right_w
            for rows in (1, 2):  # the label beside the time stamp, or under it where they would meet
                top_h = pad + rows * (line + pad) if (self.timestamp or self.colorbar) else pad
                ah = None if self.height is None else self.height - top_h - bottom_h
                small = aw < 8 or (ah is not None and ah < 8)
                if small:
                    break
                scale = aw / (xmax - xmin) if ah is None else min(aw / (xmax - xmin), ah / (zmax - zmin))
                pw, ph = max(1, round((xmax - xmin) * scale)), max(1, round((zmax - zmin) * scale))
                if not (time_w and label_w) or time_w + 2 * fs + label_w <= pw + right_w - pad:
                    break
            if with_axes and (small or aw < self.width / 2 or (ah is not None and ah < self.height / 2)):
                continue  # the axes would take more than half the image: leave them out
            if small:
                raise ValueError(f"image size {self.width}x{self.height or '?'} is too small for the plot and its "
                                 "annotations")
            break
        height = self.height or top_h + ph + bottom_h + (top_h + ph + bottom_h) % 2
        pw, ph = min(pw, aw), min(ph, height - top_h - bottom_h)
        px = (self.width - (left_w + pw + right_w)) // 2 + left_w
        py = (height - (top_h + ph + bottom_h)) // 2 + top_h
        time_box = (px, py - top_h + pad, min(px + time_w + 2, self.width), py - top_h + pad + line)
        return {"height": height, "scale": scale, "plot": (px, py, pw, ph), "pad": pad, "tick": tick, "line": line,
                "axes": with_axes, "label_xy": (min(self.width - pad, px + pw + right_w - pad), time_box[1] +
                (rows - 1) * (line + pad)), "left": px - left_w, "time": time_box if self.timestamp else None}

    def _decorations(self, limits) -> np.ndarray:
        """The image around the plot (axes, label, colour bar or legend) for ``limits``; cached."""
        key = None if self.field == "kind" else tuple(limits)
        if self._deco is not None and self._deco[0] == key:
            return self._deco[1]
        lay = self._layout
        (px, py, pw, ph), pad, tick, line = lay["plot"], lay["pad"], lay["tick"], lay["line"]
        im = Image.new("RGB", (self.width, lay["height"]), self.panel_color)
        draw = ImageDraw.Draw(im)
        draw.rectangle((px - 1, py - 1, px + pw, py + ph), outline=OUTLINE)
        drawn = [("plot", (px - 1, py - 1, px + pw + 1, py + ph + 1))] + ([("time", lay["time"])] if lay["time"] else [])

        def text(name, xy, s, anchor, optional=False):
            box = tuple(round(c) for c in draw.textbbox(xy, s, font=self.font, anchor=anchor))
            inside = box[0] >= 0 and box[1] >= 0 and box[2] <= self.width and box[3] <= lay["height"]
            if not optional or inside and not any(_overlaps(box, b) for _, b in drawn):
                draw.text(xy, s, font=self.font, fill=self.text_color, anchor=anchor)
                drawn.append((name, box))  # a tick label that would touch another element is left out

        def ticks(name, lo, hi, at, n):  # tick marks and labels from the value's pixel coordinate ``at``
            values = nice_ticks(lo, hi, n)
            labels, exp = format_ticks(values, lo, hi)
            for t, label in zip(values, labels):
                c = at(t)
                if name == "x tick":
                    draw.line((c, py + ph, c, py + ph + tick), fill=self.text_color)
                    text(name, (c, py + ph + tick + 2), label, "ma", optional=True)
                    continue
                x0 = px - 1 - tick if name == "z tick" else px + pw + pad + max(8, self.font_size)
                draw.line((x0, c, x0 + tick, c), fill=self.text_color)
                half = line / 2 + 1  # labels at the ends moved inside the axis' extent
                c = min(max(c, py + half), py + ph - half) if ph > 2 * half else py + ph / 2
                text(name, (px - tick - 3, c) if name == "z tick" else (x0 + tick + 2, c), label,
                     "rm" if name == "z tick" else "lm", optional=True)
            return exp

        if self.colorbar and self.field == "kind":
            text("label", lay["label_xy"], "particle kind", "ra")
            for k, (name, color) in enumerate((("fluid", self.fluid_color), ("wall", self.wall_color))):
                x0, y0 = px + pw + pad, py + k * (line + pad)
                draw.rectangle((x0, y0, x0 + line - 1, y0 + line - 1), fill=color)
                drawn.append(("legend", (x0, y0, x0 + line, y0 + line)))
                text("legend", (x0 + line + pad, y0), name, "la")
        elif self.colorbar:
            (lo, hi), bx, bw = limits, px + pw + pad, max(8, self.font_size)
            idx = np.rint(np.linspace(len(self.cmap) - 1, 0, ph)).astype(int)
            im.paste(Image.fromarray(np.ascontiguousarray(np.repeat(self.cmap[idx][:, None, :], bw, axis=1))), (bx, py))
            draw.rectangle((bx - 1, py - 1, bx + bw, py + ph), outline=OUTLINE)
            drawn.append(("colorbar", (bx - 1, py - 1, bx + bw + 1, py + ph + 1)))
            exp = ticks("colorbar tick", lo, hi, lambda t: py + ph - 1 - (t - lo) / (hi - lo) * (ph - 1),
                        max(2, min(8, ph // (2 * line + 4))))
            text("label", lay["label_xy"], _bracket(self.spec.label, self.spec.unit, exp), "ra")
        if lay["axes"]:
            xmin, xmax, zmin, zmax = self._window
            exp = ticks("x tick", xmin, xmax, lambda t: px + (t - xmin) * lay["scale"],
                        max(2, min(10, pw // (self._widest(xmin, xmax) + 2 * self.font_size))))
            text("x label", (px + pw / 2, py + ph + tick + 2 + line + pad), _bracket("x", "m", exp), "ma")
            exp = ticks("z tick", zmin, zmax, lambda t: py + (zmax - t) * lay["scale"], max(2, min(8, ph // (2 * line + 4))))
            upright = Image.new("L", self._text_size(_bracket("z", "m", exp)), 0)  # "z [m]", turned to read upwards
            ImageDraw.Draw(upright).text((0, 0), _bracket("z", "m", exp), font=self.font, fill=255)
            upright = upright.rotate(90, expand=True)
            box = (lay["left"] + pad, round(py + ph / 2 - upright.height / 2))
            box += (box[0] + upright.width, box[1] + upright.height)
            if not any(_overlaps(box, b) for _, b in drawn):
                im.paste(Image.new("RGB", upright.size, self.text_color), box[:2], upright)
                drawn.append(("z label", box))
        self._deco = (key, np.asarray(im).copy(), drawn)
        return self._deco[1]

"""Offscreen particle rasteriser (pure numpy, no display, no plotting library).

:class:`FrameRenderer` turns one SPH state (a dict of per-particle arrays with
the same keys as an HDF5 frame, see :mod:`taichi_sph.render.movie`) into an
RGB ``uint8`` image of shape ``(height, width, 3)``:

* every particle is a filled, anti-aliased disc of its true size (diameter =
  particle spacing ``dp`` in world units, at least 1.5 px), coloured by a
  scalar field through a colour map; wall particles (``kind == 1``) are
  always neutral grey (except in ``kind`` mode);
* anti-aliasing: each pixel gets the coverage ``clip(r + 1/2 - d, 0, 1)`` of
  every disc (``d`` = distance of the pixel centre from the disc centre, ``r``
  = disc radius, both in pixels), i.e. a linear ramp over one pixel across the
  disc edge.  Coverages of all discs touching a pixel are summed (clamped to
  1) and their colours averaged with the coverages as weights; the result is
  alpha-blended over the background.  This is order independent and fully
  vectorised (``np.bincount``), so there is no Python loop over particles;
* a colour bar with label, unit and tick values, and a time stamp, drawn with
  numpy rectangles and a small built-in bitmap font (:func:`draw_text`).

Coordinates: axis 0 of ``position`` is x (horizontal, to the right), the last
axis is z (vertical, up).  Image row 0 is the top (largest z).  Pixel ``(i, j)``
(column ``i``, row ``j``) of the plot area has its centre at
``x = xmin + (i + 0.5) / scale`` and ``z = zmax - (j + 0.5) / scale`` where
``scale`` is in pixels per metre (see :meth:`FrameRenderer.world_to_pixel`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from .colormaps import apply_colormap, get_colormap

__all__ = [
    "FIELDS",
    "FieldSpec",
    "FrameRenderer",
    "MissingFieldError",
    "auto_limits",
    "draw_text",
    "field_values",
    "nice_ticks",
    "rasterize_discs",
    "required_datasets",
    "text_size",
]

#: Smallest disc radius drawn, in pixels (so tiny particles stay visible).
MIN_RADIUS_PX = 0.75

# default colours (sRGB 0..255)
BACKGROUND = (14, 14, 18)  # plot area
PANEL = (34, 34, 40)  # margins, colour bar panel
TEXT = (232, 232, 232)
WALL = (128, 128, 128)
FLUID = (58, 118, 222)  # fluid colour in ``kind`` mode
OUTLINE = (150, 150, 150)


# ==========================================================================
# fields
# ==========================================================================


@dataclass(frozen=True)
class FieldSpec:
    """How a colour field is computed and shown.

    ``label`` and ``unit`` make the colour-bar text ``"label [unit]"``;
    ``signed`` fields use the diverging map with limits symmetric about 0.
    """

    label: str
    unit: str
    signed: bool
    cmap: str
    datasets: tuple[str, ...]


#: Supported colour fields.
FIELDS: dict[str, FieldSpec] = {
    "speed": FieldSpec("speed", "m/s", False, "viridis", ("velocity",)),
    "vx": FieldSpec("x velocity", "m/s", True, "coolwarm", ("velocity",)),
    "vz": FieldSpec("z velocity", "m/s", True, "coolwarm", ("velocity",)),
    "pressure": FieldSpec("pressure", "Pa", False, "viridis", ("pressure",)),
    "density_error": FieldSpec("density error", "-", True, "coolwarm", ("density",)),
    "eddy_viscosity": FieldSpec("eddy viscosity", "m^2/s", False, "viridis", ("eddy_viscosity",)),
    "vorticity": FieldSpec("vorticity", "1/s", True, "coolwarm", ("vorticity",)),
    "kind": FieldSpec("particle kind", "", False, "", ()),
}


class MissingFieldError(KeyError):
    """A colour field needs a dataset that the frame does not contain."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else "missing field"


def _check_field(field: str) -> FieldSpec:
    try:
        return FIELDS[field]
    except KeyError:
        raise ValueError(
            f"unknown field {field!r}; choose one of: {', '.join(FIELDS)}"
        ) from None


def required_datasets(field: str) -> tuple[str, ...]:
    """Names of the frame datasets (besides ``position``/``kind``) a field needs."""
    return _check_field(field).datasets


def field_values(frame: Mapping[str, np.ndarray], field: str, rho0: float = 1000.0) -> np.ndarray:
    """Per-particle scalar of ``field`` (shape ``(N,)``, float64, SI units).

    ``speed`` = |velocity| [m/s]; ``vx``/``vz`` = velocity components [m/s];
    ``pressure`` [Pa]; ``density_error`` = density/rho0 - 1 [-];
    ``eddy_viscosity`` [m^2/s] and ``vorticity`` [1/s] are taken from the
    datasets of that name.  ``kind`` returns the particle kind (0 fluid,
    1 wall).  Raises :class:`MissingFieldError` naming the missing dataset.
    """
    spec = _check_field(field)
    for name in spec.datasets:
        if name not in frame:
            have = ", ".join(sorted(frame)) or "none"
            raise MissingFieldError(
                f"field {field!r} needs dataset {name!r}, which this frame does not "
                f"contain (datasets present: {have})"
            )
    if field == "kind":
        return _kind(frame).astype(np.float64)
    if field in ("speed", "vx", "vz"):
        v = np.asarray(frame["velocity"], dtype=np.float64)
        if v.ndim == 1:
            v = v[:, None]
        if field == "speed":
            return np.sqrt(np.einsum("ij,ij->i", v, v))
        return v[:, 0].copy() if field == "vx" else v[:, -1].copy()
    if field == "density_error":
        return np.asarray(frame["density"], dtype=np.float64) / float(rho0) - 1.0
    return np.asarray(frame[spec.datasets[0]], dtype=np.float64).reshape(-1)


def _kind(frame: Mapping[str, np.ndarray]) -> np.ndarray:
    n = len(frame["position"])
    if "kind" in frame:
        return np.asarray(frame["kind"]).reshape(-1)
    return np.zeros(n, dtype=np.int8)


def auto_limits(
    values: np.ndarray, signed: bool, lo_pct: float = 2.0, hi_pct: float = 98.0
) -> tuple[float, float]:
    """Automatic colour limits: the ``lo_pct``..``hi_pct`` percentiles of the
    finite ``values``; for ``signed`` fields symmetric about 0
    (``+-max(|p_lo|, |p_hi|)``).  Degenerate ranges are widened so that
    ``vmin < vmax`` always holds.
    """
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return (-1.0, 1.0) if signed else (0.0, 1.0)
    lo, hi = (float(x) for x in np.percentile(v, [lo_pct, hi_pct]))
    if signed:
        m = max(abs(lo), abs(hi))
        if m <= 0.0:
            m = float(np.max(np.abs(v))) or 1.0
        return -m, m
    if hi <= lo:
        lo, hi = float(v.min()), float(v.max())
    if hi <= lo:
        d = 0.5 * abs(lo) if lo != 0.0 else 0.5
        lo, hi = lo - d, hi + d
        if float(v.min()) >= 0.0 and lo < 0.0:  # keep a non-negative field at >= 0
            lo, hi = 0.0, hi - lo
    return lo, hi


def complete_limits(
    vmin: float | None, vmax: float | None, auto: tuple[float, float]
) -> tuple[float, float]:
    """Fill missing limits from ``auto`` and make sure ``vmin < vmax``."""
    lo = float(auto[0]) if vmin is None else float(vmin)
    hi = float(auto[1]) if vmax is None else float(vmax)
    if hi <= lo:
        if vmin is None:
            lo = hi - (abs(hi) if hi != 0 else 1.0)
        else:
            hi = lo + (abs(lo) if lo != 0 else 1.0)
    return lo, hi


# ==========================================================================
# rasteriser
# ==========================================================================


def rasterize_discs(
    u: np.ndarray,
    v: np.ndarray,
    radius: float,
    colors: np.ndarray,
    width: int,
    height: int,
    background=BACKGROUND,
    max_chunk: int = 4_000_000,
) -> np.ndarray:
    """Draw anti-aliased filled discs into a new ``(height, width, 3)`` uint8 image.

    ``u``, ``v``: disc centres in pixel units (column, row; the centre of
    pixel ``(i, j)`` is at ``(i + 0.5, j + 0.5)``, row 0 at the top);
    ``radius``: disc radius in pixels (raised to :data:`MIN_RADIUS_PX`);
    ``colors``: ``(N, 3)`` colours (0..255).  Vectorised over particles, with
    the work split into chunks of at most ``max_chunk`` pixel samples.
    """
    width, height = int(width), int(height)
    bg = np.asarray(background, dtype=np.float32).reshape(3)
    npix = width * height
    r = max(float(radius), MIN_RADIUS_PX)
    reach = r + 0.5  # coverage is 0 beyond this distance
    u = np.asarray(u, dtype=np.float64).reshape(-1)
    v = np.asarray(v, dtype=np.float64).reshape(-1)
    col = np.asarray(colors, dtype=np.float32).reshape(-1, 3)
    keep = (
        np.isfinite(u) & np.isfinite(v)
        & (u > -reach) & (u < width + reach) & (v > -reach) & (v < height + reach)
    )
    if not keep.all():
        u, v, col = u[keep], v[keep], col[keep]
    acc_a = np.zeros(npix, dtype=np.float64)
    acc_c = np.zeros((3, npix), dtype=np.float64)
    n = u.size
    if n:
        k = max(1, int(math.ceil(2.0 * reach)))  # pixels per box side
        off = np.arange(k, dtype=np.int32)
        step = max(1, max_chunk // (k * k))
        for s in range(0, n, step):
            uu, vv, cc = u[s : s + step], v[s : s + step], col[s : s + step]
            # first pixel whose centre can lie within `reach` of the centre
            i0 = (np.floor(uu - reach - 0.5) + 1).astype(np.int32)
            j0 = (np.floor(vv - reach - 0.5) + 1).astype(np.int32)
            ix = i0[:, None] + off  # (m, k)
            iy = j0[:, None] + off
            dx = (ix + np.float32(0.5)) - uu[:, None].astype(np.float32)
            dy = (iy + np.float32(0.5)) - vv[:, None].astype(np.float32)
            dist = np.sqrt(dy[:, :, None] ** 2 + dx[:, None, :] ** 2)  # (m, k, k)
            cov = np.clip(np.float32(reach) - dist, 0.0, 1.0)
            okx = (ix >= 0) & (ix < width)
            oky = (iy >= 0) & (iy < height)
            if not (okx.all() and oky.all()):
                cov *= oky[:, :, None] & okx[:, None, :]
                ix = np.clip(ix, 0, width - 1)
                iy = np.clip(iy, 0, height - 1)
            lin = (iy[:, :, None] * width + ix[:, None, :]).reshape(-1)
            w = cov.reshape(-1)
            acc_a += np.bincount(lin, weights=w, minlength=npix)
            for c in range(3):
                wc = (cov * cc[:, c, None, None]).reshape(-1)
                acc_c[c] += np.bincount(lin, weights=wc, minlength=npix)
    alpha = np.minimum(acc_a, 1.0).astype(np.float32)
    inv = (1.0 / np.maximum(acc_a, 1e-12)).astype(np.float32)
    out = np.empty((npix, 3), dtype=np.float32)
    for c in range(3):
        mean_c = acc_c[c].astype(np.float32) * inv
        out[:, c] = bg[c] + alpha * (mean_c - bg[c])
    np.rint(out, out=out)
    return np.clip(out, 0, 255).astype(np.uint8).reshape(height, width, 3)


# ==========================================================================
# tiny bitmap font (5x7 cells, 2 extra rows for descenders)
# ==========================================================================

_G = {
    "0": (".###.", "#...#", "#..##", "#.#.#", "##..#", "#...#", ".###."),
    "1": ("..#..", ".##..", "..#..", "..#..", "..#..", "..#..", ".###."),
    "2": (".###.", "#...#", "....#", "...#.", "..#..", ".#...", "#####"),
    "3": ("#####", "...#.", "..#..", "...#.", "....#", "#...#", ".###."),
    "4": ("...#.", "..##.", ".#.#.", "#..#.", "#####", "...#.", "...#."),
    "5": ("#####", "#....", "####.", "....#", "....#", "#...#", ".###."),
    "6": ("..##.", ".#...", "#....", "####.", "#...#", "#...#", ".###."),
    "7": ("#####", "....#", "...#.", "..#..", ".#...", ".#...", ".#..."),
    "8": (".###.", "#...#", "#...#", ".###.", "#...#", "#...#", ".###."),
    "9": (".###.", "#...#", "#...#", ".####", "....#", "...#.", ".##.."),
    "A": (".###.", "#...#", "#...#", "#####", "#...#", "#...#", "#...#"),
    "B": ("####.", "#...#", "#...#", "####.", "#...#", "#...#", "####."),
    "C": (".###.", "#...#", "#....", "#....", "#....", "#...#", ".###."),
    "D": ("###..", "#..#.", "#...#", "#...#", "#...#", "#..#.", "###.."),
    "E": ("#####", "#....", "#....", "####.", "#....", "#....", "#####"),
    "F": ("#####", "#....", "#....", "####.", "#....", "#....", "#...."),
    "G": (".###.", "#...#", "#....", "#.###", "#...#", "#...#", ".####"),
    "H": ("#...#", "#...#", "#...#", "#####", "#...#", "#...#", "#...#"),
    "I": (".###.", "..#..", "..#..", "..#..", "..#..", "..#..", ".###."),
    "J": ("..###", "...#.", "...#.", "...#.", "...#.", "#..#.", ".##.."),
    "K": ("#...#", "#..#.", "#.#..", "##...", "#.#..", "#..#.", "#...#"),
    "L": ("#....", "#....", "#....", "#....", "#....", "#....", "#####"),
    "M": ("#...#", "##.##", "#.#.#", "#.#.#", "#...#", "#...#", "#...#"),
    "N": ("#...#", "#...#", "##..#", "#.#.#", "#..##", "#...#", "#...#"),
    "O": (".###.", "#...#", "#...#", "#...#", "#...#", "#...#", ".###."),
    "P": ("####.", "#...#", "#...#", "####.", "#....", "#....", "#...."),
    "Q": (".###.", "#...#", "#...#", "#...#", "#.#.#", "#..#.", ".##.#"),
    "R": ("####.", "#...#", "#...#", "####.", "#.#..", "#..#.", "#...#"),
    "S": (".####", "#....", "#....", ".###.", "....#", "....#", "####."),
    "T": ("#####", "..#..", "..#..", "..#..", "..#..", "..#..", "..#.."),
    "U": ("#...#", "#...#", "#...#", "#...#", "#...#", "#...#", ".###."),
    "V": ("#...#", "#...#", "#...#", "#...#", "#...#", ".#.#.", "..#.."),
    "W": ("#...#", "#...#", "#...#", "#.#.#", "#.#.#", "#.#.#", ".#.#."),
    "X": ("#...#", "#...#", ".#.#.", "..#..", ".#.#.", "#...#", "#...#"),
    "Y": ("#...#", "#...#", ".#.#.", "..#..", "..#..", "..#..", "..#.."),
    "Z": ("#####", "....#", "...#.", "..#..", ".#...", "#....", "#####"),
    "a": (".....", ".....", ".###.", "....#", ".####", "#...#", ".####"),
    "b": ("#....", "#....", "#.##.", "##..#", "#...#", "#...#", "####."),
    "c": (".....", ".....", ".###.", "#....", "#....", "#...#", ".###."),
    "d": ("....#", "....#", ".##.#", "#..##", "#...#", "#...#", ".####"),
    "e": (".....", ".....", ".###.", "#...#", "#####", "#....", ".###."),
    "f": ("..##.", ".#..#", ".#...", "###..", ".#...", ".#...", ".#..."),
    "g": (".....", ".....", ".####", "#...#", "#...#", "#...#", ".####", "....#", ".###."),
    "h": ("#....", "#....", "#.##.", "##..#", "#...#", "#...#", "#...#"),
    "i": ("..#..", ".....", ".##..", "..#..", "..#..", "..#..", ".###."),
    "j": ("...#.", ".....", "..##.", "...#.", "...#.", "...#.", "...#.", "#..#.", ".##.."),
    "k": ("#....", "#....", "#..#.", "#.#..", "##...", "#.#..", "#..#."),
    "l": (".##..", "..#..", "..#..", "..#..", "..#..", "..#..", ".###."),
    "m": (".....", ".....", "##.#.", "#.#.#", "#.#.#", "#.#.#", "#.#.#"),
    "n": (".....", ".....", "#.##.", "##..#", "#...#", "#...#", "#...#"),
    "o": (".....", ".....", ".###.", "#...#", "#...#", "#...#", ".###."),
    "p": (".....", ".....", "####.", "#...#", "#...#", "#...#", "####.", "#....", "#...."),
    "q": (".....", ".....", ".####", "#...#", "#...#", "#...#", ".####", "....#", "....#"),
    "r": (".....", ".....", "#.##.", "##..#", "#....", "#....", "#...."),
    "s": (".....", ".....", ".####", "#....", ".###.", "....#", "####."),
    "t": (".#...", ".#...", "###..", ".#...", ".#...", ".#..#", "..##."),
    "u": (".....", ".....", "#...#", "#...#", "#...#", "#..##", ".##.#"),
    "v": (".....", ".....", "#...#", "#...#", "#...#", ".#.#.", "..#.."),
    "w": (".....", ".....", "#...#", "#...#", "#.#.#", "#.#.#", ".#.#."),
    "x": (".....", ".....", "#...#", ".#.#.", "..#..", ".#.#.", "#...#"),
    "y": (".....", ".....", "#...#", "#...#", "#...#", "#...#", ".####", "....#", ".###."),
    "z": (".....", ".....", "#####", "...#.", "..#..", ".#...", "#####"),
    " ": (".....",) * 7,
    ".": (".....", ".....", ".....", ".....", ".....", ".##..", ".##.."),
    ",": (".....", ".....", ".....", ".....", ".....", ".##..", ".##..", "..#..", ".#..."),
    ":": (".....", ".##..", ".##..", ".....", ".##..", ".##..", "....."),
    ";": (".....", ".##..", ".##..", ".....", ".##..", ".##..", "..#..", ".#..."),
    "-": (".....", ".....", ".....", "#####", ".....", ".....", "....."),
    "+": (".....", "..#..", "..#..", "#####", "..#..", "..#..", "....."),
    "=": (".....", ".....", "#####", ".....", "#####", ".....", "....."),
    "[": (".###.", ".#...", ".#...", ".#...", ".#...", ".#...", ".###."),
    "]": (".###.", "...#.", "...#.", "...#.", "...#.", "...#.", ".###."),
    "(": ("...#.", "..#..", ".#...", ".#...", ".#...", "..#..", "...#."),
    ")": (".#...", "..#..", "...#.", "...#.", "...#.", "..#..", ".#..."),
    "/": (".....", "....#", "...#.", "..#..", ".#...", "#....", "....."),
    "^": ("..#..", ".#.#.", "#...#", ".....", ".....", ".....", "....."),
    "_": (".....", ".....", ".....", ".....", ".....", ".....", ".....", "#####"),
    "%": ("##...", "##..#", "...#.", "..#..", ".#...", "#..##", "...##"),
    "*": (".....", "..#..", "#.#.#", ".###.", "#.#.#", "..#..", "....."),
    "'": ("..#..", "..#..", ".#...", ".....", ".....", ".....", "....."),
    "<": ("...#.", "..#..", ".#...", "#....", ".#...", "..#..", "...#."),
    ">": (".#...", "..#..", "...#.", "....#", "...#.", "..#..", ".#..."),
    "|": ("..#..",) * 7,
    "#": (".#.#.", ".#.#.", "#####", ".#.#.", "#####", ".#.#.", ".#.#."),
    "?": (".###.", "#...#", "....#", "...#.", "..#..", ".....", "..#.."),
    "!": ("..#..", "..#..", "..#..", "..#..", "..#..", ".....", "..#.."),
}

GLYPH_W, GLYPH_H, CELL_H = 5, 7, 9  # glyph width, cap height, cell height (descenders)
ADVANCE = 6  # horizontal advance per character (unscaled)


def _build_font() -> dict[str, np.ndarray]:
    font = {}
    for ch, rows in _G.items():
        a = np.zeros((CELL_H, GLYPH_W), dtype=bool)
        for r, row in enumerate(rows):
            a[r] = [c == "#" for c in row]
        font[ch] = a
    return font


_FONT = _build_font()
_MASK_CACHE: dict[tuple[str, int], np.ndarray] = {}


def text_size(text: str, scale: int = 1) -> tuple[int, int]:
    """(width, height) in pixels of ``text`` drawn at integer ``scale``
    (height includes the descender rows)."""
    n = len(text)
    return (max(0, n * ADVANCE - 1) * scale, CELL_H * scale)


def text_mask(text: str, scale: int = 1) -> np.ndarray:
    """Boolean ``(9*scale, width)`` mask of ``text``; unknown characters are
    drawn as ``?`` (lower-case letters without a glyph fall back to upper case)."""
    key = (text, scale)
    m = _MASK_CACHE.get(key)
    if m is not None:
        return m
    cells = []
    gap = np.zeros((CELL_H, ADVANCE - GLYPH_W), dtype=bool)
    for i, ch in enumerate(text):
        g = _FONT.get(ch)
        if g is None:
            g = _FONT.get(ch.upper(), _FONT["?"])
        cells.append(g)
        if i < len(text) - 1:
            cells.append(gap)
    m = np.concatenate(cells, axis=1) if cells else np.zeros((CELL_H, 0), dtype=bool)
    if scale > 1:
        m = np.repeat(np.repeat(m, scale, axis=0), scale, axis=1)
    if len(_MASK_CACHE) > 512:
        _MASK_CACHE.clear()
    _MASK_CACHE[key] = m
    return m


def draw_text(img: np.ndarray, text: str, x: int, y: int, color=TEXT, scale: int = 1) -> None:
    """Draw ``text`` into ``img`` (H, W, 3) in place, top-left corner at
    column ``x``, row ``y`` (top of the capitals); clipped to the image."""
    m = text_mask(text, scale)
    _blit_mask(img, m, int(x), int(y), color)


def _blit_mask(img: np.ndarray, m: np.ndarray, x: int, y: int, color) -> None:
    h, w = m.shape
    H, W = img.shape[:2]
    x0, y0 = max(x, 0), max(y, 0)
    x1, y1 = min(x + w, W), min(y + h, H)
    if x1 <= x0 or y1 <= y0:
        return
    sub = m[y0 - y : y1 - y, x0 - x : x1 - x]
    img[y0:y1, x0:x1][sub] = np.asarray(color, dtype=np.uint8)


def _fill(img: np.ndarray, x0: int, y0: int, x1: int, y1: int, color) -> None:
    """Fill the rectangle [x0, x1) x [y0, y1), clipped."""
    H, W = img.shape[:2]
    x0, x1 = max(int(x0), 0), min(int(x1), W)
    y0, y1 = max(int(y0), 0), min(int(y1), H)
    if x1 > x0 and y1 > y0:
        img[y0:y1, x0:x1] = np.asarray(color, dtype=np.uint8)


def _outline(img: np.ndarray, x0: int, y0: int, x1: int, y1: int, color) -> None:
    _fill(img, x0 - 1, y0 - 1, x1 + 1, y0, color)
    _fill(img, x0 - 1, y1, x1 + 1, y1 + 1, color)
    _fill(img, x0 - 1, y0, x0, y1, color)
    _fill(img, x1, y0, x1 + 1, y1, color)


# ==========================================================================
# ticks
# ==========================================================================


def nice_ticks(vmin: float, vmax: float, n: int = 5) -> np.ndarray:
    """About ``n`` round tick values (1, 2, 2.5, 5 x 10^k steps) inside [vmin, vmax]."""
    span = float(vmax) - float(vmin)
    if not np.isfinite(span) or span <= 0:
        return np.array([vmin])
    raw = span / max(n - 1, 1)
    mag = 10.0 ** math.floor(math.log10(raw))
    step = mag * 10.0
    for f in (1.0, 2.0, 2.5, 5.0, 10.0):
        if f * mag >= raw * 0.999:
            step = f * mag
            break
    first = math.ceil(vmin / step - 1e-9)
    last = math.floor(vmax / step + 1e-9)
    ticks = np.arange(first, last + 1) * step
    ticks[np.abs(ticks) < step * 1e-9] = 0.0
    return ticks


def format_ticks(ticks: np.ndarray, vmin: float, vmax: float) -> tuple[list[str], int]:
    """Tick labels and a common power-of-ten exponent ``e`` (labels show value/10^e).

    An exponent is factored out when the largest magnitude is >= 1e4 or < 1e-2.
    """
    big = max(abs(vmin), abs(vmax))
    exp = 0
    if big > 0 and (big >= 1e4 or big < 1e-2):
        exp = int(math.floor(math.log10(big)))
    t = np.asarray(ticks, dtype=np.float64) / 10.0**exp
    step = float(np.min(np.diff(t))) if t.size > 1 else abs(float(t[0])) or 1.0
    dec = 0
    while dec < 6 and abs(round(step * 10**dec) - step * 10**dec) > 1e-6 * max(1.0, step * 10**dec):
        dec += 1
    labels = []
    for x in t:
        s = f"{x:.{dec}f}"
        if s.lstrip("-").strip("0.") == "":
            s = "0"
        labels.append(s)
    return labels, exp


# ==========================================================================
# renderer
# ==========================================================================


@dataclass
class _Layout:
    width: int
    height: int
    scale: float  # pixels per metre
    plot: tuple[int, int, int, int]  # x0, y0, w, h of the plot area
    orient: str  # "right" or "bottom"
    bar: tuple[int, int, int, int] | None  # x0, y0, w, h of the colour gradient
    time_xy: tuple[int, int]
    label_anchor: tuple[int, int, str]  # x, y, "left"/"right"
    legend_xy: tuple[int, int, str] | None


class FrameRenderer:
    """Render SPH particle frames to RGB images.

    Parameters
    ----------
    field : str
        Colour field, one of :data:`FIELDS`: ``speed``, ``vx``, ``vz``,
        ``pressure``, ``density_error``, ``eddy_viscosity``, ``vorticity``,
        ``kind``.
    size : (int, int or None)
        Image ``(width, height)`` in pixels.  With height ``None`` (or
        ``size`` a single int) the height is chosen to fit the window's
        aspect ratio (rounded up to even).  Otherwise the window is
        letterboxed into the image, keeping its aspect ratio.
    window : (xmin, xmax, zmin, zmax) or None
        World window in metres.  ``None``: the domain bounds; on
        non-periodic axes extended to include the wall particles of the first
        frame rendered (walls lie outside the fluid domain), plus half a
        particle spacing.
    vmin, vmax : float or None
        Fixed colour limits (field units); ``None`` = automatic per frame
        (2nd..98th percentile of the fluid values, symmetric about 0 for
        signed fields).  Values beyond the limits are clamped.
    dp : float
        Particle spacing [m]; discs have diameter ``dp`` (at least 1.5 px).
    rho0 : float
        Reference density [kg/m^3] (for ``density_error``).
    domain_lower, domain_upper : sequence of float
        Fluid domain bounds [m] (length = dimension).
    periodic : sequence of int/bool
        1 where an axis is periodic.
    periodic_copies : bool
        Also draw wrap-around copies of particles lying within
        ``kernel_radius`` of a periodic boundary, so periodic flows look
        continuous across the window edge.
    kernel_radius : float or None
        Width of the copied band [m]; default ``3 * dp``.
    font_scale : int or None
        Integer magnification of the 5x7 font (default from image size).
    colorbar, timestamp : bool
        Draw the colour bar (legend in ``kind`` mode) / the time stamp.
    layout : "auto", "right" or "bottom"
        Colour bar at the right (vertical) or below the plot (horizontal);
        ``auto`` picks the one giving the larger particles.
    cmap : str or (n, 3) array or None
        Override the field's default colour map.
    background, panel_color, text_color, wall_color, fluid_color : RGB tuples
        Colours of plot background, margins, text, wall particles, and fluid
        in ``kind`` mode.

    After a render, :attr:`limits` holds the colour limits used and
    :attr:`scale` the pixels per metre.
    """

    def __init__(
        self,
        field: str = "speed",
        size=(1280, 400),
        window: Sequence[float] | None = None,
        vmin: float | None = None,
        vmax: float | None = None,
        *,
        dp: float,
        rho0: float = 1000.0,
        domain_lower: Sequence[float],
        domain_upper: Sequence[float],
        periodic: Sequence[int] | None = None,
        periodic_copies: bool = False,
        kernel_radius: float | None = None,
        font_scale: int | None = None,
        colorbar: bool = True,
        timestamp: bool = True,
        layout: str = "auto",
        cmap=None,
        background=BACKGROUND,
        panel_color=PANEL,
        text_color=TEXT,
        wall_color=WALL,
        fluid_color=FLUID,
    ) -> None:
        self.field = field
        self.spec = _check_field(field)
        self.width, self.height = _parse_size(size)
        self.dp = float(dp)
        if not (self.dp > 0 and np.isfinite(self.dp)):
            raise ValueError(f"dp must be a positive length, got {dp!r}")
        self.rho0 = float(rho0)
        self.domain_lower = np.asarray(domain_lower, dtype=np.float64).reshape(-1)
        self.domain_upper = np.asarray(domain_upper, dtype=np.float64).reshape(-1)
        if self.domain_lower.size < 2 or self.domain_lower.shape != self.domain_upper.shape:
            raise ValueError("domain_lower/domain_upper must have the same length >= 2")
        dim = self.domain_lower.size
        per = np.zeros(dim, dtype=bool) if periodic is None else np.asarray(periodic).reshape(-1) != 0
        if per.size != dim:
            raise ValueError("periodic must have one entry per axis")
        self.periodic = per
        self.axes = (0, dim - 1)  # image x <- axis 0, image z <- last axis
        self.periodic_copies = bool(periodic_copies)
        self.kernel_radius = 3.0 * self.dp if kernel_radius is None else float(kernel_radius)
        self.vmin = None if vmin is None else float(vmin)
        self.vmax = None if vmax is None else float(vmax)
        if self.vmin is not None and self.vmax is not None and not self.vmin < self.vmax:
            raise ValueError(f"vmin ({vmin}) must be smaller than vmax ({vmax})")
        if window is not None:
            window = tuple(float(x) for x in window)
            if len(window) != 4 or not (window[0] < window[1] and window[2] < window[3]):
                raise ValueError("window must be (xmin, xmax, zmin, zmax) with xmin < xmax, zmin < zmax")
        self._window = window
        self.colorbar = bool(colorbar)
        self.timestamp = bool(timestamp)
        if layout not in ("auto", "right", "bottom"):
            raise ValueError("layout must be 'auto', 'right' or 'bottom'")
        self.layout_mode = layout
        self.cmap = get_colormap(cmap if cmap is not None else (self.spec.cmap or "viridis"))
        self.background = tuple(int(c) for c in background)
        self.panel_color = tuple(int(c) for c in panel_color)
        self.text_color = tuple(int(c) for c in text_color)
        self.wall_color = tuple(int(c) for c in wall_color)
        self.fluid_color = tuple(int(c) for c in fluid_color)
        ref_h = self.height if self.height else self.width / 3.0
        self.font_scale = (
            int(font_scale) if font_scale else int(min(6, max(1, round(min(self.width, 3 * ref_h) / 600))))
        )
        self.limits: tuple[float, float] | None = None
        self._layout: _Layout | None = None
        self._deco_cache: tuple[tuple, np.ndarray] | None = None
        if window is not None:
            self._layout = self._compute_layout()

    # ------------------------------------------------------------------ api
    @property
    def window(self) -> tuple[float, float, float, float] | None:
        """The world window (xmin, xmax, zmin, zmax) [m]; None until fixed."""
        return self._window

    @property
    def scale(self) -> float:
        """Pixels per metre (available once the window is fixed)."""
        return self._require_layout().scale

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) of the produced images in pixels."""
        lay = self._layout
        return (self.width, lay.height if lay else (self.height or 0))

    @property
    def plot_rect(self) -> tuple[int, int, int, int]:
        """(x0, y0, w, h) in image pixels of the area showing the window."""
        return self._require_layout().plot

    def prepare(self, frame: Mapping[str, np.ndarray]) -> None:
        """Fix the window (if automatic) and the layout from ``frame``."""
        if self._layout is not None:
            return
        if self._window is None:
            self._window = self._auto_window(frame)
        self._layout = self._compute_layout()

    def set_limits(self, vmin: float | None, vmax: float | None) -> None:
        """Fix (or with None release) the colour limits."""
        self.vmin = None if vmin is None else float(vmin)
        self.vmax = None if vmax is None else float(vmax)

    def world_to_pixel(self, x, z) -> tuple[np.ndarray, np.ndarray]:
        """Image coordinates (column, row) as floats of world points (x, z) [m];
        ``floor`` gives the pixel index."""
        lay = self._require_layout()
        xmin, _, _, zmax = self._window
        px0, py0 = lay.plot[0], lay.plot[1]
        u = px0 + (np.asarray(x, dtype=np.float64) - xmin) * lay.scale
        v = py0 + (zmax - np.asarray(z, dtype=np.float64)) * lay.scale
        return u, v

    def compute_limits(self, frame: Mapping[str, np.ndarray]) -> tuple[float, float]:
        """Colour limits this renderer would use for ``frame``."""
        if self.field == "kind":
            return (0.0, 1.0)
        if self.vmin is not None and self.vmax is not None:
            return (self.vmin, self.vmax)
        vals = field_values(frame, self.field, self.rho0)
        fluid = _kind(frame) == 0
        sel = vals[fluid] if fluid.any() else vals
        return complete_limits(self.vmin, self.vmax, auto_limits(sel, self.spec.signed))

    def particle_colors(self, frame: Mapping[str, np.ndarray]) -> np.ndarray:
        """(N, 3) uint8 colour of every particle for the current settings."""
        kind = _kind(frame)
        wall = kind == 1
        if self.field == "kind":
            col = np.empty((len(kind), 3), dtype=np.uint8)
            col[:] = self.fluid_color
        else:
            vals = field_values(frame, self.field, self.rho0)
            lo, hi = self.compute_limits(frame)
            self.limits = (lo, hi)
            col = apply_colormap(vals, lo, hi, self.cmap)
        col[wall] = self.wall_color
        return col

    def render(self, frame: Mapping[str, np.ndarray], time: float | None = None) -> np.ndarray:
        """Render ``frame`` (dict of arrays, keys as in an HDF5 frame) at
        ``time`` [s] to a new ``(height, width, 3)`` uint8 image."""
        self.prepare(frame)
        lay = self._layout
        if self.field == "kind":
            self.limits = (0.0, 1.0)
        col = self.particle_colors(frame)
        pos = np.asarray(frame["position"], dtype=np.float64)
        if pos.ndim != 2 or len(pos) != len(col):
            raise ValueError("frame['position'] must have shape (N, dim) matching the other arrays")
        x = pos[:, self.axes[0]]
        z = pos[:, self.axes[1]]
        if self.periodic_copies:
            x, z, col = self._periodic_images(x, z, col)
        xmin, _, _, zmax = self._window
        px, py, pw, ph = lay.plot
        u = (x - xmin) * lay.scale
        v = (zmax - z) * lay.scale
        plot = rasterize_discs(u, v, 0.5 * self.dp * lay.scale, col, pw, ph, self.background)
        img = self._decorations(self.limits).copy()
        img[py : py + ph, px : px + pw] = plot
        if self.timestamp and time is not None:
            tx, ty = lay.time_xy
            draw_text(img, f"t = {float(time):.3f} s", tx, ty, self.text_color, self.font_scale)
        return img

    __call__ = render

    # ------------------------------------------------------------- internals
    def _require_layout(self) -> _Layout:
        if self._layout is None:
            raise RuntimeError("window not fixed yet: pass window=... or call prepare(frame)/render(frame)")
        return self._layout

    def _auto_window(self, frame) -> tuple[float, float, float, float]:
        lo = self.domain_lower[list(self.axes)].copy()
        hi = self.domain_upper[list(self.axes)].copy()
        pos = np.asarray(frame["position"], dtype=np.float64)
        wall = _kind(frame) == 1
        for k, ax in enumerate(self.axes):
            if self.periodic[ax] or not wall.any():
                continue
            c = pos[wall, ax]
            c = c[np.isfinite(c)]
            if c.size:
                lo[k] = min(lo[k], float(c.min()) - 0.5 * self.dp)
                hi[k] = max(hi[k], float(c.max()) + 0.5 * self.dp)
        return (lo[0], hi[0], lo[1], hi[1])

    def _periodic_images(self, x, z, col):
        coords = [x, z]
        for k, ax in enumerate(self.axes):
            if not self.periodic[ax]:
                continue
            lo, hi = self.domain_lower[ax], self.domain_upper[ax]
            length = hi - lo
            c = coords[k]
            near_lo = c < lo + self.kernel_radius
            near_hi = c > hi - self.kernel_radius
            parts = [np.arange(c.size), np.flatnonzero(near_lo), np.flatnonzero(near_hi)]
            shift = np.concatenate([np.zeros(c.size), np.full(parts[1].size, length), np.full(parts[2].size, -length)])
            idx = np.concatenate(parts)
            coords = [cc[idx] for cc in coords]
            coords[k] = coords[k] + shift
            col = col[idx]
        return coords[0], coords[1], col

    def _max_label(self) -> str:
        unit = self.spec.unit
        return f"{self.spec.label} [1e-10 {unit}]"

    def _label_text(self, exp: int) -> str:
        unit = self.spec.unit
        if exp == 0:
            return f"{self.spec.label} [{unit}]"
        if unit in ("-", ""):
            return f"{self.spec.label} [1e{exp}]"
        return f"{self.spec.label} [1e{exp} {unit}]"

    def _compute_layout(self) -> _Layout:
        s = self.font_scale
        pad, m, cw = 3 * s, 4 * s, ADVANCE * s
        cap, th = GLYPH_H * s, CELL_H * s
        xmin, xmax, zmin, zmax = self._window
        wx, wz = xmax - xmin, zmax - zmin
        w, h = self.width, self.height
        is_kind = self.field == "kind"
        has_bar = self.colorbar and not is_kind
        has_legend = self.colorbar and is_kind
        time_w = text_size("t = 00000.000 s", s)[0] if self.timestamp else 0
        cands = []

        # --- "right": top strip (time, label/legend), vertical bar at the right
        bar_w = 6 * s
        top = pad + th + pad if (self.timestamp or has_bar or has_legend) else m
        rp = (4 * s + bar_w + 3 * s + 7 * cw + pad) if has_bar else m
        cands.append(("right", m, rp, top, m))

        # --- "bottom": panel under the plot (time, label, horizontal bar, ticks)
        bar_h = cap + 2
        bp = (pad + bar_h + 3 * s + cap + pad) if has_bar else (pad + th + pad)
        if not (self.timestamp or self.colorbar):
            bp = 0
        cands.append(("bottom", m, m, m, m + bp))

        if self.layout_mode != "auto":
            cands = [c for c in cands if c[0] == self.layout_mode]

        best = None
        for orient, L, R, T, B in cands:
            aw = w - L - R
            if aw < 8:
                continue
            if orient == "bottom" and has_bar:
                label_w = text_size(self._max_label(), s)[0]
                need = L + time_w + 3 * cw + label_w + cw + 60 + 4 * cw + R
                if need > w:
                    continue
            if h:
                ah = h - T - B
                if ah < 8:
                    continue
                sc = min(aw / wx, ah / wz)
            else:
                sc = aw / wx
            if best is None or sc > best[0] * (1 + 1e-9):
                best = (sc, orient, L, R, T, B)
        if best is None:
            raise ValueError(f"image size {w}x{h or '?'} is too small for the plot and its annotations")
        sc, orient, L, R, T, B = best
        pw = max(1, int(round(wx * sc)))
        ph = max(1, int(round(wz * sc)))
        if not h:
            h = T + ph + B
            h += h % 2
        pw, ph = min(pw, w - L - R), min(ph, h - T - B)
        gx = (w - (L + pw + R)) // 2
        gy = (h - (T + ph + B)) // 2
        px, py = gx + L, gy + T
        bar = None
        legend = None
        if orient == "right":
            time_xy = (px, py - top + pad)
            right_edge = min(w - pad, gx + L + pw + R - pad)
            label_anchor = (right_edge, py - top + pad, "right")
            if has_bar:
                bar = (px + pw + 4 * s, py, bar_w, ph)
            if has_legend:
                legend = (right_edge, py - top + pad, "right")
        else:
            panel_y = py + ph + m
            row_y = panel_y + pad
            time_xy = (m, row_y + (bar_h - cap) // 2 if has_bar else row_y)
            if has_bar:
                label_w = text_size(self._max_label(), s)[0]
                x1 = w - m - 4 * cw
                x0_min = m + time_w + 3 * cw + label_w + cw
                blen = max(60, min(int(0.4 * w), x1 - x0_min))
                bar = (x1 - blen, row_y, blen, bar_h)
                label_anchor = (x1 - blen - cw, row_y + (bar_h - cap) // 2, "right")
            else:
                label_anchor = (w - m, row_y, "right")
            if has_legend:
                legend = (w - m, row_y, "right")
        return _Layout(self.width, h, sc, (px, py, pw, ph), orient, bar, time_xy, label_anchor, legend)

    def _legend_items(self):
        return [("fluid", self.fluid_color), ("wall", self.wall_color)]

    def _legend_width(self) -> int:
        s = self.font_scale
        cap, cw = GLYPH_H * s, ADVANCE * s
        return sum(cap + cw + text_size(t, s)[0] + 2 * cw for t, _ in self._legend_items()) - 2 * cw

    def _decorations(self, limits) -> np.ndarray:
        """Static image parts (panel, colour bar, label) for ``limits``; cached."""
        key = (self.field, None if self.field == "kind" else tuple(limits or (0.0, 1.0)))
        if self._deco_cache is not None and self._deco_cache[0] == key:
            return self._deco_cache[1]
        lay = self._layout
        s = self.font_scale
        cap, cw = GLYPH_H * s, ADVANCE * s
        img = np.empty((lay.height, lay.width, 3), dtype=np.uint8)
        img[:] = self.panel_color
        px, py, pw, ph = lay.plot
        _outline(img, px, py, px + pw, py + ph, (70, 70, 78))
        if lay.bar is not None:
            vmin, vmax = limits
            bx, by, bw, bh = lay.bar
            n = self.cmap.shape[0]
            if lay.orient == "right":
                idx = np.rint(np.linspace(n - 1, 0, bh)).astype(int)
                img[by : by + bh, bx : bx + bw] = self.cmap[idx][:, None, :]
            else:
                idx = np.rint(np.linspace(0, n - 1, bw)).astype(int)
                img[by : by + bh, bx : bx + bw] = self.cmap[idx][None, :, :]
            _outline(img, bx, by, bx + bw, by + bh, OUTLINE)
            if lay.orient == "right":
                nt = max(3, min(8, bh // (3 * CELL_H * s)))
            else:
                nt = max(3, min(8, bw // (9 * cw)))
            ticks = nice_ticks(vmin, vmax, nt)
            for extra in range(1, 6):  # at least 3 ticks when the range allows it
                if ticks.size >= 3:
                    break
                ticks = nice_ticks(vmin, vmax, nt + extra)
            labels, exp = format_ticks(ticks, vmin, vmax)
            span = vmax - vmin
            for t, lab in zip(ticks, labels):
                f = (t - vmin) / span
                tw = text_size(lab, s)[0]
                if lay.orient == "right":
                    ty = int(round(by + bh - 1 - f * (bh - 1)))
                    _fill(img, bx + bw, ty - (s // 2), bx + bw + 2 * s, ty - (s // 2) + max(1, s // 2 + 1), TEXT)
                    draw_text(img, lab, bx + bw + 3 * s, ty - cap // 2, self.text_color, s)
                else:
                    tx = int(round(bx + f * (bw - 1)))
                    _fill(img, tx - (s // 2), by + bh, tx - (s // 2) + max(1, s // 2 + 1), by + bh + 2 * s, TEXT)
                    draw_text(img, lab, tx - tw // 2, by + bh + 3 * s, self.text_color, s)
            label = self._label_text(exp)
            ax, ay, al = lay.label_anchor
            lw = text_size(label, s)[0]
            draw_text(img, label, ax - lw if al == "right" else ax, ay, self.text_color, s)
        if lay.legend_xy is not None:
            ax, ay, _ = lay.legend_xy
            x = ax - self._legend_width()
            for text, color in self._legend_items():
                _fill(img, x, ay, x + cap, ay + cap, color)
                x += cap + cw
                draw_text(img, text, x, ay, self.text_color, s)
                x += text_size(text, s)[0] + 2 * cw
        self._deco_cache = (key, img)
        return img


def _parse_size(size) -> tuple[int, int | None]:
    if isinstance(size, (int, np.integer)):
        w, h = int(size), None
    else:
        try:
            w, h = size
        except (TypeError, ValueError):
            raise ValueError(f"size must be (width, height) or width, got {size!r}") from None
        w = int(w)
        h = None if h in (None, 0) else int(h)
    if w < 16 or (h is not None and h < 16) or w > 16384 or (h or 0) > 16384:
        raise ValueError(f"image size must be between 16 and 16384 pixels per side, got {size!r}")
    return w, h

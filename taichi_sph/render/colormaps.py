"""Perceptual colour maps as small numpy lookup tables.

Every map is a ``(256, 3)`` ``uint8`` array of sRGB colours; entry 0 is the
colour of the lower limit (``vmin``), entry 255 the colour of the upper limit
(``vmax``).

Two maps are built here, from a handful of published anchor colours, with the
interpolation done in this module (no plotting library needed):

``viridis``
    Sequential map (dark purple -> blue -> green -> yellow).  The nine anchor
    colours are the widely published 9-step samples of the viridis map
    (van der Walt & Smith); between them the colours are interpolated linearly
    in CIE L*a*b*, which keeps lightness monotonic.

``coolwarm``
    Diverging map (blue -> light grey/white -> red) after K. Moreland,
    "Diverging Color Maps for Scientific Visualization" (2009): the two end
    colours are interpolated through a neutral midpoint in Moreland's Msh
    colour space (polar CIE L*a*b*), with his hue adjustment near the
    unsaturated midpoint.

``COLORMAPS`` maps the names (plus a few aliases) to the tables.
"""

from __future__ import annotations

import numpy as np

__all__ = ["COLORMAPS", "VIRIDIS", "COOLWARM", "get_colormap", "apply_colormap"]

# --------------------------------------------------------------------------
# sRGB <-> CIE L*a*b* (D65 white point)
# --------------------------------------------------------------------------

_M_RGB2XYZ = np.array(
    [
        [0.4124564, 0.3575761, 0.1804375],
        [0.2126729, 0.7151522, 0.0721750],
        [0.0193339, 0.1191920, 0.9503041],
    ]
)
_M_XYZ2RGB = np.linalg.inv(_M_RGB2XYZ)
_WHITE = _M_RGB2XYZ @ np.ones(3)  # D65 reference white (Y = 1)


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _linear_to_srgb(c: np.ndarray) -> np.ndarray:
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1.0 / 2.4) - 0.055)


def _f_lab(t: np.ndarray) -> np.ndarray:
    d = 6.0 / 29.0
    return np.where(t > d**3, np.cbrt(t), t / (3 * d * d) + 4.0 / 29.0)


def _f_lab_inv(t: np.ndarray) -> np.ndarray:
    d = 6.0 / 29.0
    return np.where(t > d, t**3, 3 * d * d * (t - 4.0 / 29.0))


def srgb_to_lab(rgb: np.ndarray) -> np.ndarray:
    """sRGB colours in [0, 1], shape (..., 3) -> CIE L*a*b* (L in [0, 100])."""
    xyz = _srgb_to_linear(rgb) @ _M_RGB2XYZ.T
    f = _f_lab(xyz / _WHITE)
    L = 116.0 * f[..., 1] - 16.0
    a = 500.0 * (f[..., 0] - f[..., 1])
    b = 200.0 * (f[..., 1] - f[..., 2])
    return np.stack([L, a, b], axis=-1)


def lab_to_srgb(lab: np.ndarray) -> np.ndarray:
    """CIE L*a*b* -> sRGB in [0, 1] (out-of-gamut values are clipped)."""
    lab = np.asarray(lab, dtype=np.float64)
    fy = (lab[..., 0] + 16.0) / 116.0
    fx = fy + lab[..., 1] / 500.0
    fz = fy - lab[..., 2] / 200.0
    xyz = _f_lab_inv(np.stack([fx, fy, fz], axis=-1)) * _WHITE
    return _linear_to_srgb(xyz @ _M_XYZ2RGB.T)


def _to_uint8(rgb01: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(np.asarray(rgb01) * 255.0), 0, 255).astype(np.uint8)


def _hex(colours: list[str]) -> np.ndarray:
    return np.array(
        [[int(c[i : i + 2], 16) for i in (1, 3, 5)] for c in colours], dtype=np.float64
    ) / 255.0


# --------------------------------------------------------------------------
# viridis-like sequential map
# --------------------------------------------------------------------------

#: Published 9-step samples of viridis at t = 0, 1/8, ..., 1.
VIRIDIS_ANCHORS = (
    "#440154", "#472d7b", "#3b528b", "#2c728e", "#21918c",
    "#28ae80", "#5ec962", "#addc30", "#fde725",
)


def _build_sequential(anchors, n: int = 256) -> np.ndarray:
    """Piecewise-linear interpolation of anchor colours in CIE L*a*b*."""
    lab = srgb_to_lab(_hex(list(anchors)))
    xa = np.linspace(0.0, 1.0, len(anchors))
    t = np.linspace(0.0, 1.0, n)
    out = np.stack([np.interp(t, xa, lab[:, k]) for k in range(3)], axis=-1)
    return _to_uint8(lab_to_srgb(out))


# --------------------------------------------------------------------------
# Moreland diverging map in Msh space
# --------------------------------------------------------------------------


def _lab_to_msh(lab: np.ndarray) -> np.ndarray:
    L, a, b = lab
    M = float(np.sqrt(L * L + a * a + b * b))
    s = float(np.arccos(L / M)) if M > 0 else 0.0
    h = float(np.arctan2(b, a))
    return np.array([M, s, h])


def _msh_to_lab(msh: np.ndarray) -> np.ndarray:
    M, s, h = msh[..., 0], msh[..., 1], msh[..., 2]
    return np.stack(
        [M * np.cos(s), M * np.sin(s) * np.cos(h), M * np.sin(s) * np.sin(h)], axis=-1
    )


def _adjust_hue(msh_sat: np.ndarray, m_unsat: float) -> float:
    M, s, h = msh_sat
    if M >= m_unsat:
        return float(h)
    spin = s * np.sqrt(m_unsat**2 - M**2) / (M * np.sin(s))
    return float(h + spin if h > -np.pi / 3 else h - spin)


def _build_diverging(c1: str, c2: str, n: int = 256) -> np.ndarray:
    lab1, lab2 = srgb_to_lab(_hex([c1, c2]))
    m1, m2 = _lab_to_msh(lab1), _lab_to_msh(lab2)
    m_mid = max(m1[0], m2[0], 88.0)
    t = np.linspace(0.0, 1.0, n)
    out = np.empty((n, 3))
    # each half runs from its saturated end colour (u = 0) to the neutral mid (u = 1)
    for sel, u, sat in (
        (t <= 0.5, 2.0 * t, m1),
        (t > 0.5, 2.0 * (1.0 - t), m2),
    ):
        mid = np.array([m_mid, 0.0, _adjust_hue(sat, m_mid)])
        uu = u[sel][:, None]
        out[sel] = _msh_to_lab(sat[None, :] * (1.0 - uu) + mid[None, :] * uu)
    return _to_uint8(lab_to_srgb(out))


#: Moreland's published end colours of the cool-warm map (sRGB 0..255).
COOLWARM_ENDS = ("#3b4cc0", "#b40426")

VIRIDIS: np.ndarray = _build_sequential(VIRIDIS_ANCHORS)
COOLWARM: np.ndarray = _build_diverging(*COOLWARM_ENDS)
VIRIDIS.setflags(write=False)
COOLWARM.setflags(write=False)

#: Name -> (256, 3) uint8 lookup table.
COLORMAPS: dict[str, np.ndarray] = {
    "viridis": VIRIDIS,
    "coolwarm": COOLWARM,
    # aliases
    "sequential": VIRIDIS,
    "diverging": COOLWARM,
}


def get_colormap(name_or_table) -> np.ndarray:
    """Return a (256, 3) uint8 table from a name in :data:`COLORMAPS` or a table."""
    if isinstance(name_or_table, str):
        try:
            return COLORMAPS[name_or_table]
        except KeyError:
            raise ValueError(
                f"unknown colour map {name_or_table!r}; known: {', '.join(sorted(COLORMAPS))}"
            ) from None
    table = np.asarray(name_or_table)
    if table.ndim != 2 or table.shape[1] != 3 or table.shape[0] < 2:
        raise ValueError("a colour map table must have shape (n, 3)")
    return np.clip(table, 0, 255).astype(np.uint8)


def apply_colormap(values, vmin: float, vmax: float, cmap="viridis", bad=(255, 0, 255)) -> np.ndarray:
    """Map scalar values to sRGB uint8 colours, shape (..., 3).

    ``vmin`` maps to the first table entry and ``vmax`` to the last; values
    beyond the limits are clamped, NaN/inf get the ``bad`` colour.
    """
    table = get_colormap(cmap)
    n = table.shape[0]
    v = np.asarray(values, dtype=np.float64)
    span = float(vmax) - float(vmin)
    if not np.isfinite(span) or span <= 0.0:
        span = 1.0
    finite = np.isfinite(v)
    t = np.clip((np.where(finite, v, vmin) - vmin) / span, 0.0, 1.0)
    idx = np.rint(t * (n - 1)).astype(np.intp)
    out = table[idx]
    if not finite.all():
        out = out.copy()
        out[~finite] = np.asarray(bad, dtype=np.uint8)
    return out

"""Colour maps as (256, 3) uint8 lookup tables (entry 0: vmin, 255: vmax), each stored as 33 evenly spaced
sRGB samples and interpolated linearly, within 3 (viridis) and 4 (coolwarm) levels of the full tables:
``viridis`` sequential, lightness rising monotonically (van der Walt & Smith, matplotlib 2015); ``coolwarm``
diverging blue - grey - red for signed fields (K. Moreland, "Diverging Color Maps for Scientific
Visualization", 2009)."""
from __future__ import annotations

import numpy as np

__all__ = ["COLORMAPS", "VIRIDIS", "COOLWARM", "get_colormap", "apply_colormap"]

_SAMPLES = {
    "viridis": """440154 470d60 48186a 482374 472d7b 453781 424086 3e4989 3b528b 375b8d 33638d 2f6b8e 2c728e
        297a8e 26828e 23898e 21918c 1f988b 1fa088 22a785 28ae80 32b67a 3fbc73 4ec36b 5ec962 70cf57 84d44b
        98d83e addc30 c2df23 d8e219 ece51b fde725""",
    "coolwarm": """3b4cc0 445acc 4e68d8 5875e1 6282ea 6c8ff1 779af7 82a6fb 8db0fe 98b9ff a3c2fe aec9fc b9d0f9
        c3d5f4 ccd9ed d5dbe5 dddcdc e5d8d1 ecd3c5 f1ccb8 f5c4ac f7ba9f f7b093 f6a586 f4987a f08b6e eb7d62
        e46e56 dd5f4b d44e41 ca3b37 be242e b40426""",
}


def _table(samples: str, n: int = 256) -> np.ndarray:
    anchors = np.array([[int(h[k:k + 2], 16) for k in (0, 2, 4)] for h in samples.split()], dtype=np.float64)
    t, x = np.linspace(0.0, 1.0, len(anchors)), np.linspace(0.0, 1.0, n)
    return np.rint(np.column_stack([np.interp(x, t, anchors[:, c]) for c in range(3)])).astype(np.uint8)


VIRIDIS = _table(_SAMPLES["viridis"])
COOLWARM = _table(_SAMPLES["coolwarm"])
COLORMAPS = {"viridis": VIRIDIS, "coolwarm": COOLWARM}
for _t in COLORMAPS.values():
    _t.setflags(write=False)


def get_colormap(name_or_table) -> np.ndarray:
    """A table by name, or an (n, 3) array of colours (0..255) as given."""
    if isinstance(name_or_table, str):
        try:
            return COLORMAPS[name_or_table]
        except KeyError:
            raise ValueError(f"unknown colour map {name_or_table!r}; choose one of: {', '.join(COLORMAPS)}") from None
    table = np.asarray(name_or_table)
    if table.ndim != 2 or table.shape[1] != 3 or len(table) < 2:
        raise ValueError("a colour map table must have shape (n >= 2, 3)")
    return np.clip(np.rint(table), 0, 255).astype(np.uint8)


def apply_colormap(values, vmin: float, vmax: float, cmap="viridis", bad=(255, 0, 255)) -> np.ndarray:
    """(N, 3) uint8 colours of ``values`` (clamped to [vmin, vmax]); NaN and inf get ``bad``."""
    table = get_colormap(cmap)
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    finite = np.isfinite(v)
    span = float(vmax) - float(vmin)
    f = (v - float(vmin)) / (span if span > 0 else 1.0)
    idx = np.rint(np.clip(np.where(finite, f, 0.0), 0.0, 1.0) * (len(table) - 1)).astype(np.intp)
    out = table[idx]
    out[~finite] = bad
    return out

"""Offscreen rendering of SPH runs to images and movies (numpy only, no display).

* :class:`FrameRenderer` - one particle state -> RGB uint8 image (used in-run
  by the solver and by :func:`render_run`);
* :func:`render_run` - an HDF5 run file -> MP4 / GIF / PNG frames;
* :data:`COLORMAPS` - the built-in colour-map lookup tables.

Command line: ``python -m taichi_sph render RUN ...`` (see :mod:`.cli`).
"""

from .colormaps import COLORMAPS, apply_colormap
from .raster import FIELDS, FrameRenderer, MissingFieldError, auto_limits, field_values
from .movie import RenderInputError, render_run

__all__ = [
    "COLORMAPS",
    "FIELDS",
    "FrameRenderer",
    "MissingFieldError",
    "RenderInputError",
    "apply_colormap",
    "auto_limits",
    "field_values",
    "render_run",
]

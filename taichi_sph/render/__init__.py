"""Offscreen rendering of SPH runs to images and movies (numpy particles, Pillow text and axes; no display).

* :class:`FrameRenderer`: one particle state -> RGB uint8 image (in-run movies and :func:`render_run`);
* :func:`render_run`: a run file -> MP4 / GIF / PNG frames;
* :data:`COLORMAPS`: the colour-map lookup tables.

Command line: ``python -m taichi_sph render RUN ...`` (see :mod:`.cli`).
"""
from .colormaps import COLORMAPS, apply_colormap
from .movie import RenderInputError, render_run
from .raster import FIELDS, FrameRenderer, MissingFieldError, auto_limits, field_values

__all__ = ["COLORMAPS", "FIELDS", "FrameRenderer", "MissingFieldError", "RenderInputError", "apply_colormap",
           "auto_limits", "field_values", "render_run"]

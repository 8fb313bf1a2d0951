"""Render a stored run (read with :mod:`taichi_sph.io.run_file`) to an MP4, a GIF or PNG frames. Automatic
colour limits are computed once over all selected frames (2nd..98th percentile of the fluid's values,
symmetric for signed fields), so colours compare through the whole movie."""
from __future__ import annotations

import os
import time as _time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..analysis import along_channel
from ..io.run_file import RunFile, RunFileError
from .raster import (FIELDS, FrameRenderer, _kind, auto_limits, complete_limits, field_values, parse_size,
                     required_datasets)

__all__ = ["RenderInputError", "parse_size", "render_run", "select_frames"]

_MAX_LIMIT_SAMPLES = 2_000_000  # values kept to estimate the global percentiles
SURFACES = ("mean", "instantaneous")
MOVIE_SUFFIXES = (".mp4", ".mov", ".mkv", ".avi", ".webm")


class RenderInputError(ValueError):
    """Bad input to :func:`render_run` (file, field, frames, size, ...), raised before anything is written."""


def select_frames(frames, n: int) -> list[int]:
    """Frame indices from ``frames``: None (all), a slice, an int, ints, or a string ``"a:b[:c]"`` / ``"k"``;
    RenderInputError for indices outside [-n, n)."""
    if frames is None:
        return list(range(n))
    if isinstance(frames, str):  # "a:b", "a:b:c", ":b", "a:" -> slice; "k" -> [k]
        try:
            parts = frames.strip().split(":")
            if len(parts) > 3:
                raise ValueError
            frames = slice(*[int(p) if p.strip() else None for p in parts]) if len(parts) > 1 else [int(parts[0])]
        except ValueError:
            raise RenderInputError(f"bad frame range {frames!r} (expected a:b, a:b:step or a frame number)") from None
    bounds = f"out of bounds: run has {n} frames (0..{n - 1})"
    if isinstance(frames, slice):
        text = ":".join("" if b is None else str(b) for b in (frames.start, frames.stop, frames.step)).rstrip(":")
        if not (frames.start is None or -n <= frames.start < n) or not (frames.stop is None or -n <= frames.stop <= n):
            raise RenderInputError(f"frame range {text} {bounds}")
        if frames.step == 0:
            raise RenderInputError("frame step must not be 0")
        idx = list(range(n))[frames]
    else:
        idx = [int(k) for k in ([frames] if isinstance(frames, (int, np.integer)) else frames)]
        if any(not -n <= k < n for k in idx):
            raise RenderInputError(f"frame {next(k for k in idx if not -n <= k < n)} {bounds}")
        idx = [k % n for k in idx]
    if not idx:
        raise RenderInputError(f"frame selection {frames!r} selects no frames (run has {n} frames)")
    return idx


def _output_kind(out: str) -> str:
    suffix = Path(out.lower()).suffix
    if out.endswith(("/", os.sep)) or Path(out).is_dir() or suffix == "":
        return "dir"
    if suffix in MOVIE_SUFFIXES or suffix in (".gif", ".png"):
        return "movie" if suffix in MOVIE_SUFFIXES else suffix[1:]
    raise RenderInputError(f"unsupported output {out!r}: use .mp4, .gif, .png (pattern) or a directory")


def _png_names(out: str, kind: str, indices: Sequence[int]) -> list[Path]:
    if kind == "dir":
        return [Path(out) / f"frame_{i:06d}.png" for i in indices]
    try:
        if "%" in out:
            return [Path(out % i) for i in indices]
        if "{" in out:
            return [Path(out.format(i)) for i in indices]
    except (TypeError, ValueError, IndexError, KeyError):
        raise RenderInputError(f"bad PNG pattern {out!r} (use e.g. frames/f_%05d.png)") from None
    p = Path(out)
    return [p] if len(indices) == 1 else [p.with_name(f"{p.stem}_{i:06d}{p.suffix}") for i in indices]


def global_limits(run: RunFile, indices: Sequence[int], field: str, vmin=None, vmax=None):
    """Colour limits over all frames ``indices`` (the fixed ones kept)."""
    if field == "kind":
        return (0.0, 1.0)
    if vmin is not None and vmax is not None:
        return complete_limits(vmin, vmax, (vmin, vmax))
    per_frame = max(1000, _MAX_LIMIT_SAMPLES // max(1, len(indices)))
    samples = [np.zeros(0)]
    for i in indices:
        frame = run.frame(i, required_datasets(field) + ("kind", "position"))
        vals, fluid = field_values(frame, field, run.rho0), _kind(frame) == 0
        vals = vals[fluid] if fluid.any() else vals
        samples.append(vals[::int(np.ceil(vals.size / per_frame))] if vals.size > per_frame else vals)
    return complete_limits(vmin, vmax, auto_limits(np.concatenate(samples), FIELDS[field].signed))


def render_run(run_path, field: str = "speed", out: str = "media/x.mp4", fps: float = 30, size=(1280, 400),
               frames=None, vmin: float | None = None, vmax: float | None = None,
               progress: Callable[[int, int, float], None] | None = None, window=None, periodic_copies: bool = False,
               surface: str | None = None, slice_y: float | None = None, projection: bool = False,
               **renderer_options) -> dict:
    """Render the frames of a run (folder or .h5 file) to ``out``: ``*.mp4`` (H.264/yuv420p, also .mov, .mkv,
    .avi, .webm), ``*.gif``, a folder (``frame_000000.png``, ...: a path ending in ``/`` or without suffix) or
    ``*.png`` (a ``%05d`` / ``{:05d}`` pattern, or one name; several frames then get ``_000000`` suffixes).

    field: a colour field of :data:`FIELDS`; size: (width, height or None) or "WxH"; frames: None (all), a
    slice, an int, ints or "a:b[:c]"; vmin, vmax: fixed colour limits, the missing ones over all selected
    frames; progress(done, total, seconds) after each frame; window, periodic_copies and renderer_options go
    to :class:`FrameRenderer`; surface: draw the free surface z_s(x) over the particles, "mean" (the run's
    time average, /statistics/along) or "instantaneous" (each frame's, analysis.along_channel.instantaneous with
    the run's columns). A 3D run is drawn in the x-z plane: the slice at y = ``slice_y`` [m] (default the
    particle layer nearest mid-span) or with ``projection`` all particles along y (see :mod:`.raster`); its
    instantaneous surface is that of the particles drawn (the slice's, or averaged over the span for a
    projection); "mean" is the run's, averaged over the span. A 2D run refuses slice_y and projection.
    Returns frames, seconds, fps, out, files, size, vmin, vmax, field and view (what a 3D picture shows, else "").
    RenderInputError for bad input, before anything is written."""
    if field not in FIELDS:
        raise RenderInputError(f"unknown field {field!r}; choose one of: {', '.join(FIELDS)}")
    if surface is not None and surface not in SURFACES:
        raise RenderInputError(f"unknown surface {surface!r}; choose one of: {', '.join(SURFACES)}")
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise RenderInputError(f"bad fps {fps!r}") from None
    if not (fps > 0 and np.isfinite(fps)):
        raise RenderInputError(f"fps must be positive, got {fps}")
    try:
        w, h = parse_size(size)
    except ValueError as exc:
        raise RenderInputError(str(exc)) from None
    out = str(out)
    kind = _output_kind(out)
    if kind == "movie":  # H.264 in yuv420p needs even sides
        w, h = w + w % 2, (None if h is None else h + h % 2)
    t_start = _time.perf_counter()
    try:
        run = RunFile(run_path)
    except RunFileError as exc:
        raise RenderInputError(str(exc)) from None
    with run:
        if run.dimension != 3 and (slice_y is not None or projection):
            raise RenderInputError(f"--slice and --projection are for 3D runs; {run.path} is a {run.dimension}D run")
        if slice_y is not None and projection:
            raise RenderInputError("choose --slice or --projection, not both")
        indices = select_frames(frames, len(run))
        need = ("position", "kind") + required_datasets(field) + (("density", "velocity") if surface else ())
        mean_surface, columns = None, None
        if surface == "mean":
            along = run.along_statistics()
            if along is None:
                raise RenderInputError(f"{run.path} has no time-averaged surface (/statistics/along, written by a run "
                                       "with statistics.enabled); use --surface instantaneous")
            mean_surface = along_channel.surface_line(along["columns"]["x"], along["columns"]["surface"],
                                                      run.domain_lower[0], run.domain_upper[0], run.periodic[0])
        elif surface == "instantaneous":
            columns = along_channel.run_columns(run)
        for i in indices:
            missing = [name for name in ("position",) + required_datasets(field) if name not in run.group(i)]
            if missing:
                raise RenderInputError(f"field {field!r} needs dataset {missing[0]!r}, which frame "
                                       f"{run.names[i]} of {run.path} does not contain")
        try:
            renderer = FrameRenderer(field, size=(w, h), window=window, vmin=vmin, vmax=vmax, dp=run.dp,
                                     rho0=run.rho0, domain_lower=run.domain_lower, domain_upper=run.domain_upper,
                                     periodic=run.periodic, periodic_copies=periodic_copies,
                                     kernel_radius=(2.0 * run.h if run.h else None), slice_y=slice_y,
                                     projection=projection, **renderer_options)
            lo, hi = global_limits(run, indices, field, vmin, vmax)
            renderer.set_limits(lo, hi)
            renderer.prepare(run.frame(indices[0], need))
        except ValueError as exc:
            raise RenderInputError(str(exc)) from None
        if columns is not None and run.dimension == 3 and not projection:  # the slice's volume per unit span
            columns = columns | {"span": run.dp}
        done, written = 0, []

        def images():  # each frame, then the progress report once the caller has written it
            nonlocal done
            for i in indices:
                frame = run.frame(i, need)
                line = mean_surface
                if columns is not None:
                    now = along_channel.instantaneous(_rows(frame, renderer.visible(frame)), **columns)
                    line = along_channel.surface_line(now["x"], now["surface"], columns["lower"], columns["upper"],
                                                      columns["periodic"])
                yield renderer.render(frame, run.time(i), surface=line)
                done += 1
                if progress is not None:
                    progress(done, len(indices), _time.perf_counter() - t_start)

        if kind in ("dir", "png"):
            import imageio.v2 as iio

            for img, path in zip(images(), _png_names(out, kind, indices)):  # images first: its last report
                path.parent.mkdir(parents=True, exist_ok=True)
                iio.imwrite(path, img)
                written.append(path)
        else:
            target = Path(out)
            target.parent.mkdir(parents=True, exist_ok=True)
            tmp = target.with_name(f".{target.stem}.partial{target.suffix}")
            try:  # the file appears under its name only when complete
                writer = open_writer(tmp, kind, fps)
                try:
                    for img in images():
                        writer.append_data(img)
                finally:
                    writer.close()
                os.replace(tmp, target)
            except BaseException:
                tmp.unlink(missing_ok=True)
                raise
            written.append(target)
    seconds = _time.perf_counter() - t_start
    return {"frames": done, "seconds": seconds, "fps": done / seconds if seconds > 0 else float("inf"), "out": out,
            "files": [str(p) for p in written], "size": renderer.size, "vmin": lo, "vmax": hi, "field": field,
            "view": renderer.view_text}


def _rows(frame: dict, keep: np.ndarray) -> dict:
    """``frame`` with only the particles ``keep`` (its per-particle arrays cut, time and step as they are)."""
    return {k: v[keep] if np.ndim(v) and len(v) == keep.size else v for k, v in frame.items()}


def open_writer(path: Path, kind: str, fps: float):
    """An imageio writer of a movie (H.264, yuv420p) or a GIF (looping) at ``fps``."""
    import imageio.v2 as iio

    if kind == "movie":
        return iio.get_writer(str(path), format="FFMPEG", mode="I", fps=fps, codec="libx264", pixelformat="yuv420p",
                              quality=8, macro_block_size=2, ffmpeg_log_level="error")
    return iio.get_writer(str(path), format="GIF", mode="I", duration=1000.0 / fps, loop=0)

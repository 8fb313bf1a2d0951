"""Render a stored SPH run (``run.h5``) to an MP4, a GIF or PNG frames.

HDF5 layout read here (written by the solver; opened read-only):

* root attributes ``derived`` (JSON with ``dp`` [m], ``h`` [m], ``rho0``
  [kg/m^3], ...), ``domain_lower``/``domain_upper`` [m], ``periodic``
  (int8 per axis), ``case_name``;
* group ``frames`` with subgroups ``000000``, ``000001``, ... (time order),
  each with attributes ``time`` [s], ``step`` and datasets ``position``,
  ``velocity``, ``density``, ``pressure``, ``kind`` (0 fluid, 1 wall),
  optionally ``eddy_viscosity``, ``vorticity``.

Automatic colour limits are computed once over all selected frames (the
2nd..98th percentile of the fluid values, symmetric for signed fields), so
colours are comparable through the whole movie.
"""

from __future__ import annotations

import json
import os
import time as _time
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from .raster import (
    FIELDS,
    FrameRenderer,
    _kind,
    auto_limits,
    complete_limits,
    field_values,
    required_datasets,
)

__all__ = ["RenderInputError", "RunInfo", "open_run", "render_run", "resolve_run_path", "select_frames"]

#: Upper bound on the number of values kept to estimate global percentiles.
_MAX_LIMIT_SAMPLES = 2_000_000

MOVIE_SUFFIXES = (".mp4", ".mov", ".mkv", ".avi", ".webm")


class RenderInputError(ValueError):
    """Bad input to :func:`render_run` (missing/invalid file, field, frames, ...).

    Raised before anything is written."""


def resolve_run_path(run_path) -> Path:
    """``run_path`` is a run directory containing ``run.h5`` or the .h5 file."""
    p = Path(run_path)
    if p.is_dir():
        p = p / "run.h5"
    if not p.exists():
        raise RenderInputError(f"run file not found: {p}")
    if not p.is_file():
        raise RenderInputError(f"not a file: {p}")
    import h5py

    if not h5py.is_hdf5(str(p)):
        raise RenderInputError(f"not an HDF5 file: {p}")
    return p


class RunInfo:
    """Metadata of an open run file (see module docstring)."""

    def __init__(self, h5) -> None:
        self.h5 = h5
        a = h5.attrs
        if "frames" not in h5 or len(h5["frames"]) == 0:
            raise RenderInputError(f"{h5.filename}: no frames stored (group 'frames' missing or empty)")
        self.frame_names = sorted(h5["frames"].keys())
        try:
            derived = a["derived"]
            if isinstance(derived, bytes):
                derived = derived.decode()
            self.derived = json.loads(derived)
            self.dp = float(self.derived["dp"])
            self.rho0 = float(self.derived.get("rho0", 1000.0))
            self.h = float(self.derived["h"]) if "h" in self.derived else None
            self.domain_lower = np.asarray(a["domain_lower"], dtype=np.float64)
            self.domain_upper = np.asarray(a["domain_upper"], dtype=np.float64)
            dim = self.domain_lower.size
            self.periodic = np.asarray(a["periodic"]).reshape(-1) if "periodic" in a else np.zeros(dim, np.int8)
        except (KeyError, ValueError, TypeError) as exc:
            raise RenderInputError(f"{h5.filename}: missing or invalid run metadata ({exc})") from None
        name = a.get("case_name", "")
        self.case_name = name.decode() if isinstance(name, bytes) else str(name)

    def __len__(self) -> int:
        return len(self.frame_names)

    def group(self, i: int):
        return self.h5["frames"][self.frame_names[i]]

    def time(self, i: int) -> float:
        return float(self.group(i).attrs.get("time", np.nan))

    def read(self, i: int, names: Iterable[str]) -> dict[str, np.ndarray]:
        g = self.group(i)
        return {k: g[k][()] for k in names if k in g}


def open_run(run_path):
    """Open ``run_path`` (directory or .h5) read-only -> ``(h5py.File, RunInfo)``."""
    import h5py

    p = resolve_run_path(run_path)
    try:
        f = h5py.File(p, "r", locking=False)
    except OSError as exc:
        raise RenderInputError(f"cannot open {p}: {exc}") from None
    try:
        return f, RunInfo(f)
    except Exception:
        f.close()
        raise


def select_frames(frames, n: int) -> list[int]:
    """Frame indices from ``frames``: None (all), a ``slice``, an int, an
    iterable of ints, or a string ``"a:b[:c]"`` / ``"k"``.  Indices out of
    ``[-n, n)`` (or slice bounds beyond ``n``) raise :class:`RenderInputError`."""
    if frames is None:
        return list(range(n))
    if isinstance(frames, str):
        frames = parse_frames(frames)
    if isinstance(frames, slice):
        for b in (frames.start, frames.stop):
            if b is not None and not -n <= b <= n:
                raise RenderInputError(f"frame range {_fmt_slice(frames)} out of bounds: run has {n} frames (0..{n - 1})")
        if frames.start is not None and frames.start >= n and n > 0:
            raise RenderInputError(f"frame range {_fmt_slice(frames)} out of bounds: run has {n} frames (0..{n - 1})")
        if frames.step == 0:
            raise RenderInputError("frame step must not be 0")
        idx = list(range(n))[frames]
    else:
        items = [frames] if isinstance(frames, (int, np.integer)) else list(frames)
        idx = []
        for k in items:
            k = int(k)
            if not -n <= k < n:
                raise RenderInputError(f"frame {k} out of bounds: run has {n} frames (0..{n - 1})")
            idx.append(k % n)
    if not idx:
        raise RenderInputError(f"frame selection {frames!r} selects no frames (run has {n} frames)")
    return idx


def parse_frames(text: str):
    """``"a:b"``, ``"a:b:c"``, ``":b"``, ``"a:"`` -> slice; ``"k"`` -> [k]."""
    t = text.strip()
    try:
        if ":" in t:
            parts = t.split(":")
            if len(parts) > 3:
                raise ValueError
            vals = [int(p) if p.strip() else None for p in parts]
            return slice(*vals)
        return [int(t)]
    except ValueError:
        raise RenderInputError(f"bad frame range {text!r} (expected a:b, a:b:step or a frame number)") from None


def _fmt_slice(s: slice) -> str:
    txt = f"{'' if s.start is None else s.start}:{'' if s.stop is None else s.stop}"
    return txt + (f":{s.step}" if s.step is not None else "")


def _output_kind(out: str) -> str:
    low = out.lower()
    if out.endswith(("/", os.sep)) or Path(out).is_dir():
        return "dir"
    suffix = Path(low).suffix
    if suffix in MOVIE_SUFFIXES:
        return "movie"
    if suffix == ".gif":
        return "gif"
    if suffix == ".png":
        return "png"
    if suffix == "":
        return "dir"
    raise RenderInputError(f"unsupported output {out!r}: use .mp4, .gif, .png (pattern) or a directory")


def _png_names(out: str, kind: str, n: int, indices: Sequence[int]) -> list[Path]:
    if kind == "dir":
        return [Path(out) / f"frame_{i:06d}.png" for i in indices]
    if "%" in out:
        try:
            return [Path(out % i) for i in indices]
        except (TypeError, ValueError):
            raise RenderInputError(f"bad PNG pattern {out!r} (use e.g. frames/f_%05d.png)") from None
    if "{" in out:
        try:
            return [Path(out.format(i)) for i in indices]
        except (IndexError, KeyError, ValueError):
            raise RenderInputError(f"bad PNG pattern {out!r} (use e.g. frames/f_{{:05d}}.png)") from None
    if n == 1:
        return [Path(out)]
    p = Path(out)
    return [p.with_name(f"{p.stem}_{i:06d}{p.suffix}") for i in indices]


def global_limits(info: RunInfo, indices: Sequence[int], field: str, vmin=None, vmax=None):
    """Colour limits over all frames ``indices`` (fixed ones are kept)."""
    if field == "kind":
        return (0.0, 1.0)
    if vmin is not None and vmax is not None:
        return complete_limits(vmin, vmax, (vmin, vmax))
    per_frame = max(1000, _MAX_LIMIT_SAMPLES // max(1, len(indices)))
    names = tuple(required_datasets(field)) + ("kind", "position")
    samples = []
    for i in indices:
        fr = info.read(i, names)
        vals = field_values(fr, field, info.rho0)
        fluid = _kind(fr) == 0
        if fluid.any():
            vals = vals[fluid]
        if vals.size > per_frame:
            vals = vals[:: int(np.ceil(vals.size / per_frame))]
        samples.append(vals)
    allv = np.concatenate(samples) if samples else np.zeros(0)
    return complete_limits(vmin, vmax, auto_limits(allv, FIELDS[field].signed))


def render_run(
    run_path,
    field: str = "speed",
    out: str = "media/x.mp4",
    fps: float = 30,
    size=(1280, 400),
    frames=None,
    vmin: float | None = None,
    vmax: float | None = None,
    progress: Callable[[int, int, float], None] | None = None,
    window=None,
    periodic_copies: bool = False,
    **renderer_options,
) -> dict:
    """Render the frames of a run to ``out``.

    Parameters
    ----------
    run_path : run directory (containing ``run.h5``) or the .h5 file.
    field : colour field (see :data:`taichi_sph.render.raster.FIELDS`).
    out : ``*.mp4`` (H.264/yuv420p via imageio-ffmpeg; also .mov/.mkv/.avi/
        .webm), ``*.gif``, a directory (``frame_000000.png``, ...; a path
        ending in ``/`` or without suffix), or ``*.png`` (a ``%05d`` /
        ``{:05d}`` pattern, or a plain name for a single frame; several frames
        then get ``_000000`` suffixes).  Parent directories are created.
    fps : frames per second of the movie/GIF.
    size : (width, height) in pixels; height None = fit the aspect ratio.
        Odd sizes are rounded up to even for movies.
    frames : None (all), slice, int, list of ints or ``"a:b[:c]"``.
    vmin, vmax : fixed colour limits; missing ones are computed once over all
        selected frames.
    progress : called as ``progress(done, total, elapsed_seconds)`` after
        each frame.
    window, periodic_copies, **renderer_options : passed to
        :class:`~taichi_sph.render.raster.FrameRenderer`.

    Returns a dict with ``frames`` (written), ``seconds`` (wall time),
    ``fps`` (rendered frames per second), ``out``, ``size`` (w, h),
    ``vmin``, ``vmax``, ``files`` (PNG paths, or [out]).

    Raises :class:`RenderInputError` for bad input, before writing anything.
    """
    if field not in FIELDS:
        raise RenderInputError(f"unknown field {field!r}; choose one of: {', '.join(FIELDS)}")
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise RenderInputError(f"bad fps {fps!r}") from None
    if not (fps > 0 and np.isfinite(fps)):
        raise RenderInputError(f"fps must be positive, got {fps}")
    out = str(out)
    kind = _output_kind(out)
    t_start = _time.perf_counter()
    f, info = open_run(run_path)
    try:
        indices = select_frames(frames, len(info))
        need = required_datasets(field)
        for i in indices:
            g = info.group(i)
            for name in ("position",) + tuple(need):
                if name not in g:
                    raise RenderInputError(
                        f"field {field!r} needs dataset {name!r}, which frame {info.frame_names[i]} "
                        f"of {f.filename} does not contain"
                    )
        if isinstance(size, str):
            from .cli import parse_size

            try:
                size = parse_size(size)
            except ValueError as exc:
                raise RenderInputError(str(exc)) from None
        try:
            w, h = (int(size), None) if isinstance(size, (int, np.integer)) else size
            w, h = int(w), (None if h in (None, 0) else int(h))
        except (TypeError, ValueError):
            raise RenderInputError(f"bad size {size!r}") from None
        if kind in ("movie",):
            w += w % 2
            if h is not None:
                h += h % 2
        try:
            renderer = FrameRenderer(
                field,
                size=(w, h),
                window=window,
                vmin=vmin,
                vmax=vmax,
                dp=info.dp,
                rho0=info.rho0,
                domain_lower=info.domain_lower,
                domain_upper=info.domain_upper,
                periodic=info.periodic,
                periodic_copies=periodic_copies,
                kernel_radius=(2.0 * info.h if info.h else None),
                **renderer_options,
            )
        except ValueError as exc:
            raise RenderInputError(str(exc)) from None
        lo, hi = global_limits(info, indices, field, vmin, vmax)
        renderer.set_limits(lo, hi)
        read_names = ("position", "kind") + tuple(need)
        renderer.prepare(info.read(indices[0], read_names))
        W, H = renderer.size
        if kind == "movie" and H % 2:  # cannot happen (auto heights are even), but be safe
            raise RenderInputError(f"movie height must be even, got {H}")

        written: list[Path] = []
        n = len(indices)

        def frames_iter():
            for i in indices:
                fr = info.read(i, read_names)
                yield renderer.render(fr, info.time(i))

        done = 0

        def report():
            if progress is not None:
                progress(done, n, _time.perf_counter() - t_start)

        if kind in ("dir", "png"):
            import imageio.v2 as iio

            names = _png_names(out, kind, n, indices)
            for p, img in zip(names, frames_iter()):
                p.parent.mkdir(parents=True, exist_ok=True)
                iio.imwrite(p, img)
                written.append(p)
                done += 1
                report()
        else:
            target = Path(out)
            target.parent.mkdir(parents=True, exist_ok=True)
            tmp = target.with_name(f".{target.stem}.partial{target.suffix}")
            try:
                writer = _open_writer(tmp, kind, fps)
                try:
                    for img in frames_iter():
                        writer.append_data(img)
                        done += 1
                        report()
                finally:
                    writer.close()
                os.replace(tmp, target)
            except BaseException:
                try:
                    tmp.unlink()
                except OSError:
                    pass
                raise
            written.append(target)
    finally:
        f.close()
    seconds = _time.perf_counter() - t_start
    return {
        "frames": done,
        "seconds": seconds,
        "fps": done / seconds if seconds > 0 else float("inf"),
        "out": out,
        "files": [str(p) for p in written],
        "size": (W, H),
        "vmin": lo,
        "vmax": hi,
        "field": field,
    }


def _open_writer(path: Path, kind: str, fps: float):
    import imageio.v2 as iio

    if kind == "movie":
        return iio.get_writer(
            str(path),
            format="FFMPEG",
            mode="I",
            fps=fps,
            codec="libx264",
            pixelformat="yuv420p",
            quality=8,
            macro_block_size=2,
            ffmpeg_log_level="error",
        )
    # GIF (pillow plugin): duration per frame in milliseconds, loop forever
    return iio.get_writer(str(path), format="GIF", mode="I", duration=1000.0 / fps, loop=0)

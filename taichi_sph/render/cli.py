"""``python -m taichi_sph render RUN [options]`` - render a stored run to a movie.

Examples::

    python -m taichi_sph render runs/nichols --field vx --frames 10:200 --size 1920x600 --periodic-copies
    python -m taichi_sph render runs/dam_break --field pressure --out frames/   # PNGs
    python -m taichi_sph render runs/nichols --surface mean   # the time-averaged free surface over the particles
    python -m taichi_sph render runs/tank3d --slice 0.05        # 3D: the particle layer at y = 0.05 m
    python -m taichi_sph render runs/tank3d --projection        # 3D: every particle, seen from the y_min side

Bad input prints one line ``error: ...`` on stderr and returns 2 (nothing is written). Progress (frame k/n,
frames per second) goes to stderr unless ``--quiet``.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from .movie import SURFACES, RenderInputError, render_run
from .raster import FIELDS, parse_size

__all__ = ["main", "parse_size", "parse_window"]


class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # raise instead of printing the usage and exiting
        raise _UsageError(message)


def parse_window(text: str) -> tuple[float, float, float, float]:
    """``"xmin,xmax,zmin,zmax"`` (metres) -> tuple of 4 floats."""
    try:
        vals = tuple(float(v) for v in str(text).split(","))
    except ValueError:
        vals = ()
    if len(vals) != 4 or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"bad --window {text!r} (expected xmin,xmax,zmin,zmax in metres)")
    if not (vals[0] < vals[1] and vals[2] < vals[3]):
        raise ValueError(f"bad --window {text!r} (need xmin < xmax and zmin < zmax)")
    return vals


def _build_parser() -> _Parser:
    p = _Parser(prog="python -m taichi_sph render",
                description="Render a stored SPH run (run.h5) to an MP4, GIF or PNG frames.")
    p.add_argument("run", help="run directory containing run.h5, or the .h5 file")
    p.add_argument("--field", default="speed", help=f"colour field: {', '.join(FIELDS)} (default speed)")
    p.add_argument("--out", default=None,
                   help="output: *.mp4, *.gif, *.png pattern (f_%%05d.png) or a directory/ "
                        "(default <field>.mp4 in the run's folder, e.g. runs/dam_break/speed.mp4; "
                        "for a file X.h5 other than run.h5, X_<field>.mp4 beside it)")
    for flag, kw in (("--fps", dict(type=float, default=30.0, help="frames per second (default 30)")),
                     ("--size", dict(default="1280x400", help="WIDTHxHEIGHT in pixels, or WIDTH (default 1280x400)")),
                     ("--frames", dict(help="frame range a:b or a:b:step (python slice), or one index")),
                     ("--vmin", dict(type=float, help="fixed lower colour limit (field units)")),
                     ("--vmax", dict(type=float, help="fixed upper colour limit (field units)")),
                     ("--window", dict(help="world window xmin,xmax,zmin,zmax in metres")),
                     ("--periodic-copies", dict(action="store_true", help="draw wrap-around copies across periodic boundaries")),
                     ("--surface", dict(choices=SURFACES, help="draw the free surface z_s(x) over the particles: mean "
                                        "(the run's time average, /statistics/along) or instantaneous (each frame's; "
                                        "in 3D that of the particles drawn: the slice's, or averaged over the span "
                                        "for --projection)")),
                     ("--quiet", dict(action="store_true", help="no progress line"))):
        p.add_argument(flag, **kw)
    view = p.add_mutually_exclusive_group()
    view.add_argument("--slice", type=float, metavar="Y", help="3D runs: draw the particles within dp/2 of y = Y "
                      "metres (default: the particle layer nearest mid-span)")
    view.add_argument("--projection", action="store_true", help="3D runs: draw every particle, projected along y "
                      "and seen from the y_min side (the nearest hide those behind; side walls left out)")
    return p


def _default_out(run: str, field: str) -> str:
    """The run's own folder, never a tracked one: RUN_DIR/<field>.mp4 for a run folder or RUN_DIR/run.h5,
    DIR/X_<field>.mp4 for another file DIR/X.h5."""
    p = Path(run)
    if p.is_dir() or p.suffix.lower() not in (".h5", ".hdf5"):
        return str(p / f"{field}.mp4")
    return str(p.parent / (f"{field}.mp4" if p.stem == "run" else f"{p.stem}_{field}.mp4"))


class _Progress:
    """The line "render: frame k/n, r frames/s" on ``stream``, at most five times a second."""

    def __init__(self, stream) -> None:
        self.stream, self.last, self.width = stream, 0.0, 0

    def __call__(self, done: int, total: int, elapsed: float) -> None:
        if done < total and time.perf_counter() - self.last < 0.2:
            return
        self.last = time.perf_counter()
        msg = f"render: frame {done}/{total}  {done / elapsed if elapsed > 0 else 0.0:5.1f} frames/s"
        self.stream.write("\r" + msg.ljust(self.width) + ("\n" if done >= total else ""))
        self.width = len(msg)
        self.stream.flush()


def main(argv: list[str] | None = None) -> int:
    """``python -m taichi_sph render``; ``argv`` excludes the word ``render``. Returns 0 on success, 2 on bad
    input, 1 on a failure while rendering or writing."""
    try:
        args = _build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    except _UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    try:
        size = parse_size(args.size)
        window = parse_window(args.window) if args.window is not None else None
        for name in ("vmin", "vmax", "slice"):  # vmin < vmax: FrameRenderer's check
            if getattr(args, name) is not None and not math.isfinite(getattr(args, name)):
                raise ValueError(f"--{name} must be finite")
        out = args.out or _default_out(args.run, args.field)
        summary = render_run(args.run, field=args.field, out=out, fps=args.fps, size=size, frames=args.frames,
                             vmin=args.vmin, vmax=args.vmax, window=window, periodic_copies=args.periodic_copies,
                             surface=args.surface, slice_y=args.slice, projection=args.projection,
                             progress=None if args.quiet else _Progress(sys.stderr))
    except (RenderInputError, ValueError) as exc:
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # I/O or encoder failure: still one line, no traceback
        print(f"error: {type(exc).__name__}: {_one_line(exc)}", file=sys.stderr)
        return 1
    if not args.quiet:
        print(f"wrote {summary['frames']} frames ({summary['size'][0]}x{summary['size'][1]}, "
              f"{args.field} {summary['vmin']:.4g}..{summary['vmax']:.4g}"
              f"{', ' + summary['view'] if summary['view'] else ''}) to {out} "
              f"in {summary['seconds']:.1f} s ({summary['fps']:.1f} frames/s)", file=sys.stderr)
    return 0


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__

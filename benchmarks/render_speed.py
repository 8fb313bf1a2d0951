"""Rendering speed of taichi_sph.render.FrameRenderer on a synthetic channel frame.

A 2D periodic open-channel-like state: 500 x 97 fluid particles plus 3 wall
layers of 500 particles (50,000 particles, dp = 2 mm, 1.0 m x 0.194 m of
fluid), a log-law-like velocity profile with some waviness.  Renders the frame
``--reps`` times into a 1280x400 image and prints the median frames per second.

    python benchmarks/render_speed.py [--reps 15] [--field speed] [--size 1280x400]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from taichi_sph.render import FrameRenderer  # noqa: E402
from taichi_sph.render.raster import parse_size  # noqa: E402


def channel_frame(dp: float = 0.002, nx: int = 500, nz: int = 97, n_wall_layers: int = 3, seed: int = 0):
    """Synthetic frame dict (HDF5 frame keys) of a periodic channel."""
    rng = np.random.default_rng(seed)
    xs = (np.arange(nx) + 0.5) * dp
    zf = (np.arange(nz) + 0.5) * dp
    zw = -(np.arange(n_wall_layers) + 0.5) * dp
    X, Z = np.meshgrid(xs, np.r_[zf, zw])
    pos = np.c_[X.ravel(), Z.ravel()]
    kind = (pos[:, 1] < 0).astype(np.int8)
    fluid = kind == 0
    pos[fluid] += rng.normal(0.0, 0.05 * dp, (fluid.sum(), 2))  # a little disorder
    H = nz * dp
    zeta = np.clip(pos[:, 1] / H, 1e-3, 1.0)
    u = (0.6 * zeta ** (1 / 7) + 0.04 * np.sin(12 * pos[:, 0] + 30 * pos[:, 1])) * fluid
    w = 0.03 * np.cos(20 * pos[:, 0]) * np.sin(np.pi * zeta) * fluid
    n = len(pos)
    return {
        "position": pos,
        "velocity": np.c_[u, w],
        "density": 1000.0 * (1 + 0.003 * rng.standard_normal(n)),
        "pressure": 1000 * 9.81 * np.clip(H - pos[:, 1], 0, None),
        "kind": kind,
        "acceleration": np.zeros((n, 2)),
    }, (0.0, 0.0), (nx * dp, H)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=15)
    ap.add_argument("--field", default="speed")
    ap.add_argument("--size", default="1280x400")
    ap.add_argument("--periodic-copies", action="store_true")
    args = ap.parse_args(argv)
    frame, lo, hi = channel_frame()
    r = FrameRenderer(
        args.field, size=parse_size(args.size), dp=0.002, rho0=1000.0,
        domain_lower=lo, domain_upper=hi, periodic=[1, 0], periodic_copies=args.periodic_copies,
    )
    r.render(frame, 0.0)  # warm-up (window, layout, caches)
    times = []
    for k in range(args.reps):
        t0 = time.perf_counter()
        img = r.render(frame, 0.01 * k)
        times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    print(
        f"{len(frame['position'])} particles, {img.shape[1]}x{img.shape[0]} px, field {args.field}, "
        f"disc diameter {0.002 * r.scale:.2f} px: median {med * 1e3:.1f} ms/frame = {1.0 / med:.1f} frames/s "
        f"(best {1.0 / min(times):.1f}, {args.reps} reps)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

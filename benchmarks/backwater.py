"""Backwater on a mild rough slope: the reference study's channel fed through an inflow and held at a raised
tailwater, against the gradually varied flow equation integrated with the friction slope of the same closure
(cases/backwater.toml is case_text(); docs/boundaries.md, "Backwater", has the measurements). The hydrostatic
split has one still-water level, which must lie below the surface everywhere (``--level``): where the surface
falls below it, the water column opens up.

The flume is cases/nichols.toml's channel (S0 = 0.004, the rough bed's drag, the mixing length, the hydrostatic
split), fed the periodic channel's own averaged profile and discharge (cases/data/nichols_profile.csv, as
cases/long_flume.toml: q = 0.01459 m^2/s, whose normal depth is about 50 mm, Fr = 0.42, a mild slope), and held
at a tailwater ``--tailwater`` above it at x = ``--length``: an M1 curve, the depth falling upstream towards
the normal depth. It is checked against

    dh/dx = (S0 - S_f(h)) / (1 - Fr^2),    Fr^2 = q^2 / (g_n h^3)      (Chow 1959, eq. 9-13)

integrated upstream from the tailwater depth at x = L, where S_f(h) is the slope at which the closure's 1D
equilibrium at depth h carries q (equilibrium.friction_slope, tabulated over the depths the profile spans).
This tests the SPH solver's streamwise momentum balance, with its own friction, against the closure's in a
flow that is not uniform; it does not test the closure against the experiment. Measured over the last
``--window`` seconds of the run, in columns 0.05 m wide along x (the volume per length):

- the depth h(x) against the GVF depth at 0.1 m <= x <= L - 0.1 m: the largest and the rms relative error,
  the depths at the upstream end and how much it rises along the reach (SPH against GVF);
- for scale: the closure's normal depth for q (S_f = S0), and how far the GVF profile lies above it upstream;
- steadiness: how much the depth profile of the last window differs from the window before it (the largest
  change along x), and the discharge out over the discharge in.

    python benchmarks/backwater.py [--length 1.5] [--dp 0.002] [--tailwater 0.058] [--level 0.054] [--end 10]
                                   [--threads 2] [--feed periodic] [--run RUN] [--keep DIR] [--set KEY=VALUE,...]
"""
import argparse
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from hydraulic_jump import last_states, piezometric_depth  # noqa: E402
from long_flume import (TABLE, fed_by, flume_sections, periodic_statistics, reference_config,  # noqa: E402
                        render_case, table_feed)

from taichi_sph.analysis.hydraulics import gradually_varied_profile  # noqa: E402

EDGE = 0.1  # m: the columns this close to a buffer are left out of the comparison


def case_text(length: float = 1.5, dp: float = 0.002, tailwater: float = 0.058, level: float = 0.054,
              end: float = 10.0, interval: float = 0.25) -> str:
    """The backwater case file: the flume of long_flume.py, fed the
    periodic channel's profile and discharge (cases/data/nichols_profile.csv), with the water starting level at
    ``level`` (also the hydrostatic split's level) and the tailwater at ``tailwater``."""
    sections, _, q = flume_sections(length, dp, end, interval, level=level, tailwater=tailwater, table=TABLE,
                                     start="inflow")  # the water starts carrying the inflow's discharge
    sections[0] = ("[case]", {"description": f"Backwater: rough-bed flume, {length:g} m, tailwater {tailwater * 1e3:g} mm"})
    return render_case([
        f"Backwater on a mild rough slope (written by benchmarks/backwater.py: case_text({length:g})): the channel",
        f"of cases/nichols.toml (S0 = 0.004, bed drag, mixing length, the hydrostatic split at {level * 1e3:g} mm),",
        f"{length:g} m long, fed the periodic channel's profile and discharge q = {q:.6g} m^2/s",
        f"({TABLE.relative_to(TABLE.parents[1])}, normal depth about 50 mm, Fr = 0.42: a mild slope) and held at a",
        f"tailwater of {tailwater * 1e3:g} mm: an M1 backwater curve. What it is measured against:",
        'docs/boundaries.md, "Backwater".'], sections)


def friction_slope_of(dp: float, q: float, depths: np.ndarray, g: float):
    """S_f(h) of cases/nichols.toml's closure at spacing dp for the discharge q: tabulated at ``depths`` with
    equilibrium.friction_slope, interpolated linearly in log S_f against log h."""
    from taichi_sph.equilibrium import friction_slope, model_keywords
    from taichi_sph.parameters import derive

    config = reference_config(dp)
    model = model_keywords(config, derive(config))
    table = np.log([friction_slope(float(h), q, g=g, **model) for h in depths])
    logs = np.log(depths)
    return lambda h: float(np.exp(np.interp(math.log(h), logs, table)))


def normal_depth(friction, slope: float, depths: np.ndarray) -> float:
    """The depth at which S_f(h) = S0 (bisection within ``depths``)."""
    lo, hi = float(depths[0]), float(depths[-1])
    if not friction(lo) > slope > friction(hi):
        return float("nan")
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if friction(mid) > slope else (lo, mid)
    return 0.5 * (lo + hi)


def measure(h5: Path, window: float = 2.0) -> dict:
    """The run's time-averaged depths along x over the last ``window`` seconds against the GVF profile."""
    from taichi_sph.analysis.along_channel import last_window

    w = last_window(h5, 2.0 * window, lambda dp, length: (0.0, length, 0.05))
    config = w["config"]
    length, dp = config["domain"]["upper"][0], config["particles"]["spacing"]
    q, control = config["inflow"]["discharge"], config["outflow"]["tailwater_depth"]
    slope, g = config["gravity"]["slope"], config["gravity"]["magnitude"]
    g_normal = g * math.cos(math.atan(slope))
    late = w["times"] >= w["end"] - window - 1e-9
    depth, before = w["depth"][late].mean(axis=0), w["depth"][~late].mean(axis=0)
    inside = (w["x"] >= EDGE) & (w["x"] <= length - EDGE)
    x = w["x"][inside]
    spans = np.linspace(0.8 * depth[inside].min(), 1.1 * max(control, depth[inside].max()), 13)
    friction = friction_slope_of(dp, q, spans, g)
    gvf = gradually_varied_profile(np.r_[x, length], control, q, slope, friction, g_normal)[:-1]
    normal = normal_depth(friction, slope, spans)
    error = depth[inside] / gvf - 1.0
    # the other two readings of the depth (as benchmarks/hydraulic_jump.py reads them): a point gauge (the top
    # particle + dp/2) and a bed piezometer (p / (rho0 g_n) + z of the fluid within 2 dp of the bed)
    states, _, _ = last_states(h5, window)
    half = 0.5 * (w["x"][1] - w["x"][0])
    surface = np.nanmean(w["surface_top"][late], axis=0)[inside]
    piezometric = np.array([piezometric_depth(states, config["fluid"]["density"], dp, c - half, c + half, g=g_normal)
                            for c in x])
    return {"x": x, "depth": depth[inside], "surface": surface, "piezometric": piezometric,
            "gvf": gvf, "error": error, "max_error": float(np.abs(error).max()),
            "rms_error": float(np.sqrt(np.mean(error ** 2))), "normal": normal, "control": control, "q": q,
            "q_in": w["q_in"], "q_out": w["q_out"], "change": float(np.abs(depth - before)[inside].max()),
            "end": w["end"], "length": length, "dp": dp}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--length", type=float, default=1.5, help="inflow to tailwater [m] (default 1.5)")
    ap.add_argument("--dp", type=float, default=0.002)
    ap.add_argument("--tailwater", type=float, default=0.058, help="tailwater depth [m] (default 0.058)")
    ap.add_argument("--level", type=float, default=0.054, help="the water's starting level and the hydrostatic "
                                                               "split's [m] (default 0.054)")
    ap.add_argument("--end", type=float, default=10.0)
    ap.add_argument("--window", type=float, default=2.0, help="averaging window at the end [s] (default 2)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--feed", choices=("table", "periodic"), default="table",
                    help="the inflow: the shipped case's (cases/data/nichols_profile.csv, the periodic channel at "
                         "dp = 2 mm) or the periodic channel run here (or --periodic) at --dp")
    ap.add_argument("--periodic", help="a finished run folder of cases/nichols.toml for --feed periodic")
    ap.add_argument("--run", help="measure this run folder instead of running the case")
    ap.add_argument("--keep", help="folder to keep the run in (default: a temporary one)")
    ap.add_argument("--set", default="", metavar="KEY=VALUE,...",
                    help="other case keys, e.g. numerics.density_relaxation=kernel_sum (comma-separated)")
    args = ap.parse_args(argv)
    from taichi_sph.bench import _parse_overrides
    try:
        overrides = _parse_overrides(args.set) if args.set else {}
    except ValueError as error:
        ap.error(f"--set: {error}")
    cost = None
    with tempfile.TemporaryDirectory() as tmp:
        if args.run:
            h5 = Path(args.run) / "run.h5"
        else:
            from taichi_sph.assemble import run_generated
            from taichi_sph.runtime import ensure_taichi

            ensure_taichi(threads=args.threads)
            folder = Path(args.keep or tmp)
            feed = table_feed()
            if args.feed == "periodic":
                feed = fed_by(*periodic_statistics(Path(args.periodic) if args.periodic else None,
                                                   folder / "periodic", args.dp))
            text = case_text(args.length, args.dp, args.tailwater, args.level, args.end)
            h5, cost = run_generated(text, folder / "backwater", "backwater.toml", dict(feed, **overrides))
        m = measure(h5, args.window)
    print(f"{m['length']:g} m at dp = {m['dp'] * 1e3:g} mm, q = {m['q']:.6g} m^2/s, the closure's normal depth "
          f"{m['normal'] * 1e3:.2f} mm, tailwater {m['control'] * 1e3:.2f} mm; {m['end'] - args.window:g}-{m['end']:g} s")
    print("| x [m] | h SPH [mm] | h GVF [mm] | error | surface (top + dp/2) [mm] | piezometric [mm] |")
    print("|---|---|---|---|---|---|")
    for k in np.unique(np.searchsorted(m["x"], np.arange(EDGE, m["length"] - EDGE + 1e-9, 0.2))):
        k = min(k, len(m["x"]) - 1)
        print(f"| {m['x'][k]:.2f} | {m['depth'][k] * 1e3:.2f} | {m['gvf'][k] * 1e3:.2f} | {100 * m['error'][k]:+.2f}% | "
              f"{m['surface'][k] * 1e3:.2f} | {m['piezometric'][k] * 1e3:.2f} |")
    print()
    print("| reading | rise along the reach [mm] (GVF: {:.2f}) | largest / rms departure from the GVF depth |".format(
        (m["gvf"][-1] - m["gvf"][0]) * 1e3))
    print("|---|---|---|")
    for name, key in (("volume per length", "depth"), ("surface", "surface"), ("piezometric", "piezometric")):
        e = m[key] / m["gvf"] - 1.0
        print(f"| {name} | {(m[key][-1] - m[key][0]) * 1e3:.2f} | {100 * np.abs(e).max():.2f}% / "
              f"{100 * np.sqrt(np.mean(e ** 2)):.2f}% |")
    print()
    print("| depth error, largest [%] | rms [%] | h upstream SPH / GVF [mm] | depth rise along the reach, SPH / GVF [mm] | "
          "GVF above the normal depth, upstream [mm] | change over the last window [mm] | q out / q in |"
          + (" particles | steps | wall [min] |" if cost else ""))
    print("|---|---|---|---|---|---|---|" + ("---|---|---|" if cost else ""))
    rise, rise_gvf = m["depth"][-1] - m["depth"][0], m["gvf"][-1] - m["gvf"][0]
    print(f"| {100 * m['max_error']:.2f} | {100 * m['rms_error']:.2f} | {m['depth'][0] * 1e3:.2f} / "
          f"{m['gvf'][0] * 1e3:.2f} | {rise * 1e3:.2f} / {rise_gvf * 1e3:.2f} | {(m['gvf'][0] - m['normal']) * 1e3:.2f} | "
          f"{m['change'] * 1e3:.2f} | {m['q_out'] / m['q_in']:.4f} |"
          + (f" {cost['particles']:,} | {cost['steps']:,} | {cost['wall'] / 60:.1f} |" if cost else ""))


if __name__ == "__main__":
    main()

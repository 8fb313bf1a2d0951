"""A long rough-bed flume fed through an inflow buffer and drained through a tailwater buffer, against the
periodic channel of the same model (cases/long_flume.toml is case_text()).

The flume is the reference study's channel (cases/nichols.toml: H = 50 mm, S0 = 0.004, the rough bed's drag,
the mixing length, dp = 2 mm) made ``--length`` long with open ends: the inflow delivers q = U_1D H, the bulk
velocity of the closure's own 1D equilibrium at that depth, with the equilibrium's velocity profile and a depth
that follows the flow in front of it (a subcritical inflow); the outflow buffer holds the tailwater at H. The
water starts at the equilibrium profile everywhere. Uniform flow is the state this has to keep: the depth
constant along x, the discharge through every section equal to the inflow's, and a velocity profile that does
not depend on x once the flow has developed from the inflow's profile to the SPH channel's own. Measured over
the last ``--window`` seconds from the frames:

- the depth (fluid volume per length) along x, its spread, and the discharges created and removed;
- the mean velocity profile u(z) of the middle reach (``--reach``, in fractions of the length) in bins of dp
  from the bed, as the periodic channel's statistics bin it, its bulk velocity (q/h over the reach), and the
  rms of its difference from the periodic channel's profile in u* = sqrt(g S0 H);
- the development length: from where on every 0.1 m segment's profile, up to the reach's end, lies within
  0.1 u* rms of the middle reach's.

The periodic channel is cases/nichols.toml as shipped (run here at ``--dp`` unless ``--periodic`` names its run
folder). The SPH channel's bulk velocity is not exactly the 1D equilibrium's (at dp = 4 mm it is 8% below), and
the flume, whose inflow sets q, carries q/h: ``--feed periodic`` feeds it the periodic channel's own discharge
and averaged profile instead, the state in which a flume with neutral ends must stay uniform.

    python benchmarks/long_flume.py [--length 2.0] [--end 12] [--threads 2] [--feed periodic] [--periodic runs/nichols] [--keep DIR]
"""
import argparse
import math
import sys
import tempfile
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

NICHOLS = ROOT / "cases" / "nichols.toml"
TABLE = ROOT / "cases" / "data" / "nichols_profile.csv"  # the periodic channel's profile, fed by the shipped flume
SEGMENT = 0.1     # m: the development length's segments
TOLERANCE = 0.1   # u*: a segment within this rms of the middle reach's profile has developed


def reference_config(dp: float):
    """cases/nichols.toml at spacing dp, its periodic length rounded to a whole number of spacings."""
    from taichi_sph.config import load

    ref = tomllib.loads(NICHOLS.read_text())
    top, block = ref["domain"]["upper"], ref["fluid_blocks"][0]["upper"]
    x = max(1, round(top[0] / dp)) * dp
    return load(NICHOLS, {"particles.spacing": dp, "domain.upper": [x, top[1]], "fluid_blocks[0].upper": [x, block[1]]})


def equilibrium_bulk_velocity(depth: float, dp: float) -> float:
    """U_1D: the mean over the depth of the closure's 1D equilibrium (cases/nichols.toml's model)."""
    from taichi_sph.parameters import derive
    from taichi_sph.scenes import model_equilibrium_profile

    config = reference_config(dp)
    z = (np.arange(2000) + 0.5) * depth / 2000
    return float(model_equilibrium_profile(config, derive(config), z, [(None, depth, None)]).mean())


def toml_value(value) -> str:
    """A TOML literal: strings quoted, booleans lower case, floats in their shortest form, lists of those."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return f"{value:.6g}"


def flume_sections(length: float, dp: float, end: float, interval: float, level: float | None = None,
                   tailwater: float | None = None, table: Path | None = None,
                   start: str = "equilibrium") -> tuple[list, float, float]:
    """The sections of a flume case on cases/nichols.toml's channel, and its depth H and inflow discharge q:
    water and the hydrostatic split's level at ``level`` (default H), the inflow starting there, the tailwater
    held at ``tailwater`` (default H). The inflow feeds the closure's 1D equilibrium at H (q = U_1D H, its
    profile), or, given a ``table`` written by :func:`write_table`, that profile and its discharge. ``start``: the
    water's initial profile (fluid.initial_profile)."""
    ref = tomllib.loads(NICHOLS.read_text())
    depth = ref["fluid_blocks"][0]["upper"][1]
    level, tailwater = level or depth, tailwater or depth
    if table is None:
        q, feed = equilibrium_bulk_velocity(depth, dp) * depth, {"profile": "equilibrium"}
    else:
        q, feed = table_discharge(table), {"profile": "table", "table": str(table.relative_to(NICHOLS.parent))}
    f, t, d = ref["fluid"], ref["turbulence"], ref["bed_drag"]
    return [
        ("[case]", {"description": f"Rough-bed flume, {length:g} m long, inflow and tailwater buffers"}),
        ("[domain]", {"lower": [0.0, 0.0], "upper": [length, ref["domain"]["upper"][1]]}),
        ("[walls]", {"z_min": ref["walls"]["z_min"]}),
        ("[[fluid_blocks]]", {"lower": [0.0, 0.0], "upper": [length, level]}),
        ("[particles]", {"spacing": dp}),
        # without the hydrostatic split the pair forces' spurious shear stress slows the flow (docs/physics.md)
        ("[fluid]", {"viscosity": f["viscosity"], "initial_profile": start, "hydrostatic_split": True,
                     "max_velocity": f["max_velocity"]}),
        ("[gravity]", {"slope": ref["gravity"]["slope"]}),
        ("[turbulence]", {"model": t["model"], "z0": t["z0"]}),
        ("[bed_drag]", {"enabled": True, **{k: d[k] for k in ("drag_coefficient", "zone_thickness", "sphere_diameter")}}),
        ("[inflow]", {"enabled": True, "discharge": q, "depth": level, **feed, "depth_control": "follow"}),
        ("[outflow]", {"control": "tailwater", "tailwater_depth": tailwater}),
        ("[time]", {"end": end}),
        ("[output]", {"interval": interval, "formats": ["hdf5"]}),  # a frame of the 2 m flume is about 5 MB
    ], depth, q


def render_case(header: list[str], sections: list) -> str:
    """A case file: the ``header`` comment lines, then each (name, keys) section."""
    lines = [f"# {line}" if line else "#" for line in header]
    for name, keys in sections:
        lines += [name] + [f"{k} = {toml_value(v)}" for k, v in keys.items()] + [""]
    return "\n".join(lines)


def case_text(length: float = 2.0, dp: float = 0.002, end: float = 12.0, interval: float = 0.25,
              table: Path | None = TABLE) -> str:
    """The flume's case file (cases/long_flume.toml is case_text()); table=None feeds the 1D equilibrium."""
    sections, _, q = flume_sections(length, dp, end, interval, table=table)
    feed = ([f"buffer at x = 0 feeding the periodic channel's own flow (cases/nichols.toml at dp = 2 mm: its",
             f"averaged profile, {table.relative_to(NICHOLS.parent)}, and discharge q = U h = {q:.6g} m^2/s, a depth"]
            if table else
            [f"buffer at x = 0 feeding q = U_1D H = {q:.6g} m^2/s (the closure's 1D equilibrium: its profile, a depth"])
    return render_case([
        f"A {length:g} m rough-bed flume (written by benchmarks/long_flume.py: case_text({length:g})): the channel of",
        "cases/nichols.toml (H = 50 mm, S0 = 0.004, bed drag, mixing length, the hydrostatic split) with an inflow",
        *feed,
        f"that follows the flow) and a tailwater buffer holding H at x = {length:g} m. What it is measured against:",
        'docs/boundaries.md, "Long flume".'], sections)


def table_feed(table: Path = TABLE) -> dict:
    """The override that points a generated flume case at ``table`` by its full path (run_generated runs the
    case in its out folder, where the case's path relative to cases/ means nothing)."""
    return {"inflow.table": str(table)}


def write_table(periodic: dict, path: Path, source: str) -> None:
    """The periodic channel's averaged profile u(z) as an inflow.table CSV, its discharge U h in a comment."""
    p, s = periodic["profiles"], periodic["scalars"]
    keep = np.isfinite(p["u"]) & (p["z"] <= s["depth"])
    q = float(s["bulk_velocity"]) * float(s["depth"])
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f:
        f.write(f"# The periodic channel's time-averaged velocity profile: {source}, its /statistics, written by\n"
                f"# benchmarks/long_flume.py --write-table. z: height above the bed [m], u [m/s].\n"
                f"# q = {q:.6g} m^2/s (its bulk velocity {float(s['bulk_velocity']):.6g} m/s times its depth "
                f"{float(s['depth']):.6g} m)\nz,u\n")
        f.writelines(f"{z:.6e},{u:.6e}\n" for z, u in zip(p["z"][keep], np.maximum(p["u"][keep], 0.0)))


def table_discharge(path: Path) -> float:
    """The discharge q a :func:`write_table` CSV states."""
    for line in path.read_text().splitlines():
        if line.startswith("# q = "):
            return float(line.split()[3])
    raise ValueError(f"{path}: no '# q = ... m^2/s' line")


def binned_profile(states, lower: float, upper: float, dp: float, top: float) -> tuple[np.ndarray, np.ndarray]:
    """Bin centres z and the mean u of the particles with lower <= x < upper in each bin of height dp from the
    bed (z = 0) up to ``top``, over all ``states`` (NaN in an empty bin)."""
    n = int(math.ceil(top / dp - 1e-9))
    total, count = np.zeros(n), np.zeros(n)
    for s in states:
        x, z, u = s["position"][:, 0], s["position"][:, -1], s["velocity"][:, 0]
        keep = (x >= lower) & (x < upper) & (z >= 0.0) & (z < n * dp)
        b = np.floor(z[keep] / dp).astype(np.int64)
        total += np.bincount(b, weights=u[keep], minlength=n)
        count += np.bincount(b, minlength=n)
    with np.errstate(invalid="ignore"):
        return (np.arange(n) + 0.5) * dp, total / count


def rms_in_water(a: np.ndarray, b: np.ndarray, z: np.ndarray, dp: float, depth: float) -> float:
    """rms of a - b over the bins wholly below the surface (their top at most depth - dp/2)."""
    use = (z + 0.5 * dp <= depth - 0.5 * dp) & np.isfinite(a) & np.isfinite(b)
    return float(np.sqrt(np.mean((a[use] - b[use]) ** 2)))


def measure(h5: Path, periodic: dict, window: float = 2.0, reach: tuple = (0.5, 0.85),
            until: float | None = None) -> dict:
    """The flume's depths, discharges, middle-reach profile and development length over the last ``window``
    seconds (of those up to ``until``, if given), against ``periodic`` (the periodic channel's statistics:
    analysis.channel.load_statistics)."""
    from taichi_sph.analysis.along_channel import column_sums, last_window
    from taichi_sph.io.run_file import open_run

    w = last_window(h5, window, lambda dp, length: (dp, length - dp, 0.05), until=until)
    config, end = w["config"], w["end"]
    length, dp = config["domain"]["upper"][0], config["particles"]["spacing"]
    with open_run(h5) as run:
        mass, g_x = run.mass, float(run.derived["gravity"][0])
        states = [run.frame(i, fluid_only=True) for i in range(len(run))
                  if end - window - 1e-9 <= run.time(i) <= end + 1e-9]
    lo, hi = reach[0] * length, reach[1] * length
    volume = flux = 0.0
    for s in states:
        sums = column_sums(s["position"][:, 0], s["position"][:, -1], s["velocity"][:, 0], mass / s["density"],
                           lower=lo, width=hi - lo, n=1, dp=dp, periodic=False)
        volume, flux = volume + sums["volume"][0], flux + sums["flux"][0]
    depth_mid = volume / (hi - lo) / len(states)
    top = config["domain"]["upper"][1]
    z, u_mid = binned_profile(states, lo, hi, dp, top)
    p = periodic["profiles"]
    u_star = math.sqrt(g_x * periodic["scalars"]["depth"])
    u_periodic = np.interp(z, p["z"], p["u"], left=np.nan, right=np.nan)
    segments = []
    for a in np.arange(0.0, hi - SEGMENT + 1e-9, SEGMENT):
        _, u_seg = binned_profile(states, a, a + SEGMENT, dp, top)
        segments.append((a, rms_in_water(u_seg, u_mid, z, dp, depth_mid) / u_star))
    developed = [a for k, (a, _) in enumerate(segments) if all(d <= TOLERANCE for _, d in segments[k:])]
    inside = (w["x"] >= 0.1) & (w["x"] <= length - 0.1)
    depth_mean = w["depth"].mean(axis=0)
    return {"q_in": w["q_in"], "q_out": w["q_out"], "depth_mid": depth_mid, "bulk_mid": flux / volume,
            "bulk_periodic": float(periodic["scalars"]["bulk_velocity"]), "u_star": u_star,
            "profile_rms": rms_in_water(u_mid, u_periodic, z, dp, depth_mid) / u_star,
            "depth_min": float(depth_mean[inside].min()), "depth_max": float(depth_mean[inside].max()),
            "development": developed[0] if developed else float("nan"), "segments": segments,
            "z": z, "u_mid": u_mid, "u_periodic": u_periodic, "x": w["x"], "depth": depth_mean, "reach": (lo, hi),
            "end": end}


def periodic_statistics(folder: Path | None, out: Path, dp: float = 0.002) -> tuple[dict, Path]:
    """The periodic channel's statistics and its run.h5: from ``folder`` (a run of cases/nichols.toml), or run
    at spacing dp into out."""
    from taichi_sph.analysis.channel import load_statistics

    if folder is None:
        from taichi_sph.assemble import run_generated

        h5, _ = run_generated(NICHOLS.read_text(), out, "nichols.toml", {"particles.spacing": dp})
        folder = h5.parent
    return load_statistics(folder), Path(folder) / "run.h5"


def fed_by(periodic: dict, h5: Path) -> dict:
    """The case keys that feed the flume the periodic channel's own flow: its discharge U h and its averaged
    profile u(z) (inflow.profile = "table" read from its run.h5)."""
    s = periodic["scalars"]
    return {"inflow.discharge": float(s["bulk_velocity"]) * float(s["depth"]), "inflow.profile": "table",
            "inflow.table": str(Path(h5).resolve())}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--length", type=float, default=2.0, help="inflow to tailwater [m] (default 2.0)")
    ap.add_argument("--dp", type=float, default=0.002)
    ap.add_argument("--end", type=float, default=12.0)
    ap.add_argument("--window", type=float, default=2.0, help="averaging window at the end [s] (default 2)")
    ap.add_argument("--reach", default="0.5,0.85", help="the middle reach, fractions of the length (default 0.5,0.85)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--feed", choices=("table", "equilibrium", "periodic"), default="table",
                    help="the inflow: the shipped case's (cases/data/nichols_profile.csv: the periodic channel's "
                         "profile and discharge at dp = 2 mm), the closure's 1D equilibrium (q = U_1D H), or the "
                         "periodic channel run here (or --periodic) at --dp")
    ap.add_argument("--periodic", help="a finished run folder of cases/nichols.toml (default: run it here)")
    ap.add_argument("--run", help="measure this flume run folder instead of running the flume")
    ap.add_argument("--keep", help="folder to keep the runs in (default: a temporary one)")
    ap.add_argument("--write-table", metavar="CSV", help="write the periodic channel's profile and discharge to "
                                                         "CSV (as cases/data/nichols_profile.csv) and stop")
    ap.add_argument("--until", help="measure the windows ending at these times, e.g. 4,6,8,10,12 [s] (default: "
                                    "the run's last window)")
    args = ap.parse_args(argv)
    reach = tuple(float(v) for v in args.reach.split(","))
    from taichi_sph.runtime import ensure_taichi

    ensure_taichi(threads=args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.keep or tmp)
        periodic, periodic_h5 = periodic_statistics(Path(args.periodic) if args.periodic else None,
                                                    folder / "periodic", args.dp)
        if args.write_table:
            source = f"cases/nichols.toml at dp = {args.dp * 1e3:g} mm"
            write_table(periodic, Path(args.write_table), source)
            print(f"wrote {args.write_table}: q = {table_discharge(Path(args.write_table)):.6g} m^2/s")
            return
        cost = None
        if args.run:
            h5 = Path(args.run) / "run.h5"
        else:
            from taichi_sph.assemble import run_generated

            table = TABLE if args.feed == "table" else None
            feed = fed_by(periodic, periodic_h5) if args.feed == "periodic" else table_feed() if table else {}
            h5, cost = run_generated(case_text(args.length, args.dp, args.end, table=table), folder / "flume",
                                     "long_flume.toml", feed)
        ends = [float(t) for t in args.until.split(",")] if args.until else [None]
        rows = [measure(h5, periodic, args.window, reach, until) for until in ends]
    m = rows[-1]
    print(f"middle reach {m['reach'][0]:g}-{m['reach'][1]:g} m, {args.window:g} s windows; u* = {m['u_star']:.4f} m/s")
    print("| window [s] | q out / q in | depth, middle reach [mm] | depth along x, least-most [mm] | "
          "U, middle reach [m/s] | U periodic [m/s] | U / U periodic - 1 | u(z) - u_periodic(z), rms / u* | "
          "development length [m] |" + (" particles | steps | wall [min] |" if cost else ""))
    print("|---|---|---|---|---|---|---|---|---|" + ("---|---|---|" if cost else ""))
    for m in rows:
        print(f"| {m['end'] - args.window:g}-{m['end']:g} | {m['q_out'] / m['q_in']:.4f} | {m['depth_mid'] * 1000:.2f} | "
              f"{m['depth_min'] * 1000:.2f}-{m['depth_max'] * 1000:.2f} | {m['bulk_mid']:.4f} | {m['bulk_periodic']:.4f} | "
              f"{100 * (m['bulk_mid'] / m['bulk_periodic'] - 1):+.2f}% | {m['profile_rms']:.3f} | {m['development']:.1f} |"
              + (f" {cost['particles']:,} | {cost['steps']:,} | {cost['wall'] / 60:.1f} |" if cost else ""))
    print("segments (x [m]: profile rms against the middle reach's / u*): "
          + ", ".join(f"{a:.1f}: {d:.3f}" for a, d in m["segments"]))

if __name__ == "__main__":
    main()

"""A broad-crested weir (a rectangular sill on a horizontal bed) in free flow: the depth on the crest against the
critical depth y_c = (q^2/g)^(1/3), and the discharge coefficient from the upstream head against the published
value for a rectangular-profile weir (docs/boundaries.md regenerates its table from this script;
cases/broad_crested_weir.toml is case_text() of it).

The inflow buffer feeds q at x = 0 with a depth that follows the flow (the weir sets the upstream depth); the
sill, P high and L long, stands on the bed from x = x0; behind it a 1:5 ramp takes the stream down to the bed,
which ends in a free outfall, so the weir flows free (modular). Bed, sill and ramp are free-slip unless --wall
no_slip; the SPS stress uses the mixing-length eddy viscosity (measured from the local bed and depth) unless
--turbulence says otherwise (none: only the artificial viscosity). The start is near the expected steady state (the pool at the depth a weir of C_d = 0.85 would hold,
moving at the inflow's speed, and water y_c deep at rest on the crest), so the pool has little to fill or
drain; it settles within about 8 s. Measured over the last ``window`` seconds, from the frames (fluid volume
per length, analysis/along_channel.py): the upstream depth h1 between 4 and 2 heads upstream of the sill, the
total head H1 = h1 - P + (q/h1)^2/(2g) above the crest, C_d = q / ((2/3)^(3/2) sqrt(g) H1^(3/2)) with q the
inflow's measured discharge, and the depth above the crest along it (at its middle and its least), against
y_c. The check is q against H1 and the crest's control: a solver whose pool were too deep or too shallow by a
few per cent of H1 moves C_d by 1.5 times as much.

    python benchmarks/broad_crested_weir.py [--q 0.015,0.008] [--dp 0.004] [--wall free_slip] [--threads 1]
                                            [--turbulence mixing_length|smagorinsky|none] [--end 10] [--keep DIR]
"""
import argparse
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from taichi_sph.analysis.hydraulics import critical_depth, weir_discharge_coefficient  # noqa: E402

G = 9.81
# Bos (1989), Discharge Measurement Structures, 3rd ed., ILRI Publ. 20 (the rectangular-profile
# weir): C_d = 0.848 for 0.08 <= H1/L <= 0.33, in q = C_d (2/3)^(3/2) sqrt(g) H1^(3/2)
BOS_CD, BOS_RANGE = 0.848, (0.08, 0.33)


def geometry(q: float, sill: float = 0.05, crest: float = 0.2) -> dict:
    """The weir's layout for a discharge q [m^2/s]: the expected head (C_d = 0.85), the sill's position x0 (six
    expected heads and a buffer's room downstream of the inflow) and the domain's length (the crest, the 1:5 ramp
    behind it and 0.15 m of bed to the outfall)."""
    yc = critical_depth(q, G)
    head = (q / (0.85 * (2.0 / 3.0) ** 1.5 * math.sqrt(G))) ** (2.0 / 3.0)
    x0 = round(max(0.25, 6.0 * head + 0.05), 2)
    return {"yc": yc, "head": head, "x0": x0, "sill": sill, "crest": crest, "length": x0 + crest + 5.0 * sill + 0.15,
            "ramp": 5.0 * sill,
            "pool": sill + head - (q / (sill + head)) ** 2 / (2.0 * G)}


def case_text(q: float = 0.015, dp: float = 0.004, end: float = 10.0, interval: float = 0.05, sill: float = 0.05,
              crest: float = 0.2, wall: str = "free_slip", turbulence: str = "mixing_length") -> str:
    """The case file of a weir passing ``q`` (cases/broad_crested_weir.toml is case_text()); ``turbulence``: the
    turbulence.model of the SPS stress (none: no section, an inviscid weir but for the artificial viscosity)."""
    g = geometry(q, sill, crest)
    x0, x1, pool, yc = g["x0"], g["x0"] + crest, g["pool"], g["yc"]
    fall = math.sqrt(2.0 * G * (sill + 1.5 * yc))  # the speed the stream gains falling from the crest's head to the bed
    height = math.ceil((pool + 0.05) / 0.05) * 0.05
    # the pool moving at the inflow's speed, the water on the crest at rest (a block moving off the sill's back
    # face, or faster than the pool, opens a gap that the continuity equation turns into a 5% density error within
    # a few steps); the ramp behind the sill starts dry
    blocks = [(0.0, x0, 0.0, pool, q / pool), (x0, x1, sill, sill + yc, 0.0)]
    lines = [
        f"# A broad-crested weir (written by benchmarks/broad_crested_weir.py: case_text({q:g}, dp={dp:g}, end={end:g})):",
        f"# q = {q:g} m^2/s enters at x = 0 (inflow buffer, its depth following the pool), passes a rectangular sill",
        f"# {sill * 1000:g} mm high and {crest * 1000:g} mm long at x = {x0:g} m, runs down a 1:5 ramp behind it and leaves over a",
        f"# free outfall at x = {g['length']:g} m.",
        f"# y_c = {yc * 1000:.2f} mm; a weir of C_d = 0.85 holds the pool {pool * 1000:.1f} mm deep. The start is that",
        "# pool and y_c of still water on the crest. The depth on the crest against y_c, and C_d from the upstream",
        "# head against Bos (1989): docs/boundaries.md#broad-crested-weir, tests/test_weir.py.",
        "[case]",
        f'description = "Broad-crested weir, q = {q:g} m^2/s over a {sill * 1000:g} mm x {crest * 1000:g} mm sill, free flow"',
        "",
        "[domain]",
        "lower = [0.0, 0.0]",
        f"upper = [{g['length']:.6g}, {height:g}]",
        "",
        "[walls]",
        f'z_min = "{wall}"',
        "",
        "[bed]",
        "# the sill's back: a ramp down from its crest (the box's top) to the floor, under the box up to its back face",
        f"profile = [[0.0, 0.0], [{x0 + 0.5 * crest:.6g}, 0.0], [{x1:.6g}, {sill - dp:g}], [{x1 + g['ramp']:.6g}, 0.0], [{g['length']:.6g}, 0.0]]",
        "",
        "[[obstacles]]",
        f"lower = [{x0:.6g}, 0.0]",
        f"upper = [{x1:.6g}, {sill:g}]",
        f'wall = "{wall}"',
        "",
    ]
    for lo, hi, bottom, top, u in blocks:
        lines += ["[[fluid_blocks]]", f"lower = [{lo:.6g}, {bottom:.6g}]", f"upper = [{hi:.6g}, {top:.6g}]",
                  f"velocity = [{u:.6g}, 0.0]", ""]
    lines += [
        "[particles]",
        f"spacing = {dp:g}",
        "",
        "[fluid]",
        f"# c0 = 25 times the speed sqrt(2 g (P + 1.5 y_c)) = {fall:.3g} m/s that the stream gains falling from the crest",
        "# to the bed: the front running onto the dry ramp and bed compresses the water by about v / c0",
        f"sound_speed = {25.0 * fall:.3g}",
        "",
        "[viscosity]",
        "artificial_alpha = 0.03",
        "",
    ]
    if turbulence != "none":
        lines += ["[turbulence]", "# the eddy viscosity of the shear layers over the crest takes the energy a real weir loses",
                  "# (the mixing length from the local bed and depth; docs/boundaries.md#broad-crested-weir)",
                  f'model = "{turbulence}"', ""]
    lines += [
        "[inflow]",
        "enabled = true",
        f"discharge = {q:g}",
        f"depth = {pool:.6g}",
        'depth_control = "follow"',
        "",
        "[outflow]",
        'control = "free_outfall"',
        "",
        "[time]",
        f"end = {end:g}",
        "",
        "[output]",
        f"interval = {interval:g}",
        'formats = ["hdf5"]',
        "",
    ]
    return "\n".join(lines)


def measure(h5: Path, window: float = 1.0) -> dict:
    """The weir's upstream depth, head, C_d and crest depths over the last ``window`` seconds of a run."""
    from taichi_sph.analysis.along_channel import last_window

    w = last_window(h5, window, lambda dp, length: (0.0, length, 2.0 * dp), g_normal=G)
    config, x, depth, times, q_in, q_out = w["config"], w["x"], w["depth"], w["times"], w["q_in"], w["q_out"]
    dp = config["particles"]["spacing"]
    box = config["obstacles"][0]
    x0, x1, sill = box["lower"][0], box["upper"][0], box["upper"][1]
    guess = geometry(q_in, sill, x1 - x0)["head"]
    station = (x >= x0 - 4.0 * guess) & (x <= x0 - 2.0 * guess)
    h1_t = depth[:, station].mean(axis=1)
    h1 = float(h1_t.mean())
    head = h1 - sill + (q_in / h1) ** 2 / (2.0 * G)
    on_crest = (x > x0 + 2.0 * dp) & (x < x1 - 2.0 * dp)  # the columns wholly over the crest
    crest = depth[:, on_crest].mean(axis=0)
    middle = np.abs(x - 0.5 * (x0 + x1)) <= 2.0 * dp
    yc = critical_depth(q_in, G)
    return {"q_in": q_in, "q_out": q_out, "h1": h1, "head": head, "head_over_crest": head / (x1 - x0),
            "cd": float(weir_discharge_coefficient(q_in, head, G)), "yc": yc,
            "crest_middle": float(depth[:, middle].mean()), "crest_least": float(crest.min()),
            "crest_least_x": float(x[on_crest][np.argmin(crest)] - x0),
            "h1_drift": float(np.polyfit(times, h1_t, 1)[0] * window) if len(times) > 1 else 0.0,
            "profile_x": x, "profile": depth.mean(axis=0)}


def run_weir(q: float, dp: float, out: Path, end: float, wall: str = "free_slip",
             turbulence: str = "mixing_length") -> tuple[dict, dict]:
    from taichi_sph.assemble import run_generated

    h5, cost = run_generated(case_text(q, dp=dp, end=end, wall=wall, turbulence=turbulence), out, "weir.toml")
    return measure(h5), cost


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--q", default="0.015,0.008", help="discharges per unit width [m^2/s], comma-separated")
    ap.add_argument("--dp", type=float, default=0.004)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--end", type=float, default=10.0)
    ap.add_argument("--wall", default="free_slip", choices=("free_slip", "no_slip"), help="the bed's and the sill's walls")
    ap.add_argument("--turbulence", default="mixing_length", choices=("none", "smagorinsky", "mixing_length"),
                    help="turbulence.model (default: the case's mixing length; none: no SPS stress)")
    ap.add_argument("--keep", help="folder to keep the runs in (default: a temporary one)")
    args = ap.parse_args(argv)
    from taichi_sph.runtime import ensure_taichi
    ensure_taichi(threads=args.threads)
    print(f"Bos (1989), rectangular-profile weir: C_d = {BOS_CD} for {BOS_RANGE[0]} <= H1/L <= {BOS_RANGE[1]}")
    print("| q [m^2/s] | dp [mm] | y_c [mm] | h1 [mm] | H1 [mm] | H1/L | C_d | C_d / Bos - 1 | crest depth, middle / y_c "
          "| least / y_c (at x - x0) | h1 moved over the last 1 s [mm] | q out / q in | particles | steps | wall [min] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.keep or tmp)
        for q in (float(v) for v in args.q.split(",")):
            m, cost = run_weir(q, args.dp, folder / f"q{q:g}", args.end, args.wall, args.turbulence)
            print(f"| {q:g} | {args.dp * 1000:g} | {m['yc'] * 1000:.2f} | {m['h1'] * 1000:.2f} | {m['head'] * 1000:.2f} | "
                  f"{m['head_over_crest']:.3f} | {m['cd']:.3f} | {100 * (m['cd'] / BOS_CD - 1):+.1f}% | "
                  f"{m['crest_middle'] / m['yc']:.3f} | {m['crest_least'] / m['yc']:.3f} ({m['crest_least_x'] * 1000:.0f} mm) | "
                  f"{m['h1_drift'] * 1000:+.2f} | {m['q_out'] / m['q_in']:.3f} | {cost['particles']:,} | {cost['steps']:,} | "
                  f"{cost['wall'] / 60:.1f} |", flush=True)


if __name__ == "__main__":
    main()

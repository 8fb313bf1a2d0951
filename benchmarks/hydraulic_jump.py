"""Hydraulic jumps on a horizontal bed at Froude numbers 2, 4 and 6, against Belanger's sequent depths
(docs/boundaries.md regenerates its table from this script; cases/hydraulic_jump.toml is case_text(2, end=3)).

Each jump: a supercritical stream y1 = 20 mm deep at Fr1 enters through the inflow buffer; a tailwater buffer
at x = 1.2 m holds Belanger's sequent depth y2 = y1 (sqrt(1 + 8 Fr1^2) - 1)/2. The start is the jump's own
shape in steps (the stream up to x = 0.3 m, the depth rising to y2 over 4 y2 in six blocks, each moving at
q / depth): a tailwater standing as a vertical wall would collapse onto the stream as a dam break, and its
splash reached 4 m/s (Mach 0.1 at c0 = 40 m/s) at Fr1 = 4. On a frictionless bed the jump stands still only
where the momentum flux on both sides balances: its position over the last second, measured here, shows
whether the SPH jump satisfies Belanger's balance. The start drains some of the tailwater through the outflow
buffer, which then refills it: at Fr1 = 4 the outflow was still 8% short of the inflow at 3 s, so the runs go
to 6 s (at Fr1 = 2, 3 s suffice). Measured over the last second of each run, from the frames:
the depth (fluid volume per length, analysis/along_channel.py) upstream (0.03-0.15 m) and downstream (the last
0.3 m but 0.05 m), Fr1 from the measured q and y1, their ratio against Belanger's, and the position of the
jump (where the depth first passes halfway from y1 to y2) and how far it moved; and the momentum coefficients
beta = h int u^2 dz / q^2 over both windows, with the sequent depth Belanger's balance gives when they enter it
(beta1 q^2/y1 + g y1^2/2 = beta2 q^2/y2 + g y2^2/2; Belanger's own ratio has beta = 1 on both sides).
The depths are also read as a point gauge and a bed piezometer would read them: the surface (the top particle
+ dp/2 of each 25 mm column) and the piezometric depth at the bed (p / (rho0 g) + z of the fluid within 2 dp of
it), each with its own ratio against Belanger's for the Fr1 it gives. Behind a strong jump the roller leaves
the particle arrangement open (docs/boundaries.md, benchmarks/jump_momentum.py), so the water's volume per
length falls short of the column it fills and the three differ.

    python benchmarks/hydraulic_jump.py [--froude 2,4,6] [--threads 1] [--end 6.0] [--y1 0.02] [--dp 0.0025] [--length 1.2]
                                     [--toe 0.3] [--sound 25] [--keep FOLDER] [--set KEY=VALUE,...]
                                     [--history SECONDS] [--run FOLDER [--window SECONDS]]
"""
import argparse
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from taichi_sph.analysis.hydraulics import belanger_ratio  # noqa: E402

G = 9.81


def case_text(froude: float, y1: float = 0.02, dp: float = 0.0025, toe: float = 0.3, length: float = 1.2,
              end: float = 6.0, interval: float = 0.05, sound: float = 25.0) -> str:
    """The case file of a jump at ``froude`` (cases/hydraulic_jump.toml is case_text(2, end=3.0)), its sound
    speed ``sound`` times the stream's."""
    v1 = froude * math.sqrt(G * y1)
    q = v1 * y1
    y2 = belanger_ratio(froude) * y1
    rise, steps = 4.0 * y2, 6
    blocks = [(0.0, toe, y1)]
    for k in range(steps):
        blocks.append((toe + k * rise / steps, toe + (k + 1) * rise / steps, y1 + (y2 - y1) * (k + 1) / (steps + 1)))
    blocks.append((toe + rise, length, y2))
    height = max(0.1, math.ceil(3.0 * y2 / 0.05) * 0.05)  # the roller throws drops up: at 2 y2 one left the top
    lines = [
        f"# A hydraulic jump on a horizontal bed (written by benchmarks/hydraulic_jump.py: case_text({froude:g}, end={end:g})): a",
        f"# supercritical stream y1 = {y1 * 1000:g} mm deep at Froude number {froude:g} enters at x = 0 (inflow buffer) and meets a",
        f"# tailwater held at Belanger's sequent depth y2 = {belanger_ratio(froude):.4g} y1 = {y2 * 1000:.4g} mm at x = {length:g} m (outflow buffer).",
        "# The start is the jump's shape in steps, each block moving at q / depth; the bed is free-slip (Belanger's",
        "# balance has no bed friction). Where the jump settles, and the depths on either side against",
        "# y2/y1 = (sqrt(1 + 8 Fr1^2) - 1)/2: docs/boundaries.md, tests/test_hydraulic_jump.py.",
        "[case]",
        f'description = "Hydraulic jump at Fr1 = {froude:g} on a horizontal bed, inflow and tailwater buffers"',
        "",
        "[domain]",
        "lower = [0.0, 0.0]",
        f"upper = [{length:g}, {height:g}]",
        "",
        "[walls]",
        'z_min = "free_slip"',
        "",
    ]
    for lo, hi, depth in blocks:
        lines += ["[[fluid_blocks]]", f"lower = [{lo:.6g}, 0.0]", f"upper = [{hi:.6g}, {depth:.6g}]",
                  f"velocity = [{q / depth:.6g}, 0.0]", ""]
    lines += [
        "[particles]",
        f"spacing = {dp:g}",
        "",
        "[fluid]",
        f"# c0 = {sound:g} v1: jets in the roller reach twice the stream's speed (at c0 = 20 v1 one passed Mach 0.1 at",
        "# Fr1 = 4, t = 1.09 s)",
        f"sound_speed = {sound * v1:.4g}",
        "",
        "[viscosity]",
        "artificial_alpha = 0.03",
        "",
        "[inflow]",
        "enabled = true",
        f"discharge = {q:.6g}",
        f"depth = {y1:g}",
        "",
        "[outflow]",
        'control = "tailwater"',
        f"tailwater_depth = {y2:.6g}",
        "",
        "[time]",
        f"end = {end:g}",
        "",
        "[output]",
        f"interval = {interval:g}",
        "",
    ]
    return "\n".join(lines)


def momentum_coefficient(states, mass: float, dp: float, lower: float, upper: float) -> float:
    """beta = h int u^2 dz / q^2 between x = lower and upper over ``states`` (fluid frames: position, velocity,
    density; the column sums of (m/rho), (m/rho) u and (m/rho) u^2 averaged over them): 1 for a velocity uniform
    over the depth, more where it varies over it (4/3 for one rising linearly from 0; Chow 1959, sec. 2-8).
    Belanger's balance assumes 1 on both sides."""
    from taichi_sph.analysis.along_channel import column_sums

    depth = discharge = square = 0.0
    for s in states:
        x, z, u, volume = s["position"][:, 0], s["position"][:, -1], s["velocity"][:, 0], mass / s["density"]
        sums = [column_sums(x, z, w, volume, lower=lower, width=upper - lower, n=1, dp=dp, periodic=False)
                for w in (u, u * u)]
        depth += sums[0]["volume"][0]
        discharge += sums[0]["flux"][0]
        square += sums[1]["flux"][0]
    return float(depth * square / discharge ** 2) if discharge else float("nan")


def piezometric_depth(states, rho0: float, dp: float, lower: float, upper: float, g: float = G) -> float:
    """The depth a piezometer at the bed reads between x = lower and upper: the mean of p / (rho0 g) + z over
    the fluid particles within 2 dp of the bed (z = 0) in ``states``. Equal to the depth where the pressure is
    hydrostatic and the water fills its column; above the volume per length where the arrangement has opened
    (a kernel sum below the lattice's), since the column's weight then stands on a taller column."""
    heads = []
    for s in states:
        x, z = s["position"][:, 0], s["position"][:, -1]
        near = (x >= lower) & (x <= upper) & (z < 2.0 * dp)
        heads.append(s["pressure"][near] / (rho0 * g) + z[near])
    heads = np.concatenate(heads)
    return float(heads.mean()) if len(heads) else float("nan")


def last_states(h5: Path, window: float) -> tuple[list, float, float]:
    """The fluid frames of the last ``window`` seconds of a run, its particle mass and its spacing."""
    from taichi_sph.io.run_file import open_run

    with open_run(h5) as run:
        end = run.time(len(run) - 1)
        states = [run.frame(i, fluid_only=True) for i in range(len(run)) if run.time(i) >= end - window - 1e-9]
        return states, run.mass, run.resolved_config["particles"]["spacing"]


def end_reaches(x: np.ndarray, length: float) -> tuple[np.ndarray, np.ndarray]:
    """The columns where y1 and y2 are read: 0.03-0.15 m from the inflow face, and 0.3-0.05 m before the outflow's."""
    return (x >= 0.03) & (x <= 0.15), (x >= length - 0.3) & (x <= length - 0.05)


def jump_positions(x: np.ndarray, profiles: np.ndarray, half: float) -> np.ndarray:
    """Per frame (a row of ``profiles``, the depth at ``x``): where the depth first passes ``half``, interpolated
    (as the tailgate reads it)."""
    from taichi_sph.tailgate import jump_position

    return np.array([jump_position(x, depth, half, x[-1]) for depth in profiles])


def position_history(h5: Path, every: float = 1.0) -> list[tuple[float, float, float, float]]:
    """The jump's position over the whole run: (end of each interval of ``every`` seconds, the mean position in it,
    its range, the mean depth the tailwater held in it), with the half-way depth of the last second's y1 and y2
    (as measure finds them)."""
    import h5py

    from taichi_sph.analysis.along_channel import last_window

    with h5py.File(h5, "r", locking=False) as f:
        d = f["diagnostics"]
        held_time, held = d["time"][:], None
        if "jump_position" in d and np.isfinite(d["jump_position"][:]).any():  # a tailgate held it
            held = d["tailwater_depth"][:]

    w = last_window(h5, 1e9, lambda dp, length: (dp, length - dp, 0.025), g_normal=G)
    x, profiles, times = w["x"], w["depth"], w["times"]
    length = w["config"]["domain"]["upper"][0]
    last = times >= times[-1] - 1.0 - 1e-9
    up, down = end_reaches(x, length)
    y1, y2 = profiles[last][:, up].mean(), profiles[last][:, down].mean()
    position = jump_positions(x, profiles, 0.5 * (y1 + y2))
    out = []
    for end in np.arange(every, times[-1] + 1e-9, every):
        inside = (times > end - every + 1e-9) & (times <= end + 1e-9)
        if inside.any():
            rows = (held_time > end - every + 1e-9) & (held_time <= end + 1e-9)
            depth = float(held[rows].mean()) if held is not None and rows.any() else math.nan
            out.append((float(end), float(position[inside].mean()), float(np.ptp(position[inside])), depth))
    return out


def measure(h5: Path, window: float = 1.0) -> dict:
    """The jump's depths, Froude number and position over the last ``window`` seconds of a run."""
    from taichi_sph.analysis.along_channel import last_window

    w = last_window(h5, window, lambda dp, length: (dp, length - dp, 0.025), g_normal=G)
    length = w["config"]["domain"]["upper"][0]
    x, profiles, times, q_in, q_out = w["x"], w["depth"], w["times"], w["q_in"], w["q_out"]
    up, down = end_reaches(x, length)
    y1, y2 = float(profiles[:, up].mean()), float(profiles[:, down].mean())
    position = jump_positions(x, profiles, 0.5 * (y1 + y2))
    def belanger_for(upstream: float) -> float:  # Belanger's ratio for the Fr1 of the measured q and this y1
        return float(belanger_ratio(q_in / (upstream * math.sqrt(G * upstream))))

    froude = q_in / (y1 * math.sqrt(G * y1))
    slope = np.polyfit(times, position, 1)[0] if len(times) > 1 else 0.0
    states, mass, dp = last_states(h5, window)
    beta1, beta2 = (momentum_coefficient(states, mass, dp, x[mask][0], x[mask][-1]) for mask in (up, down))
    # what a point gauge reads: the top particle + dp/2 of each column (empty columns left out), on a flat bed
    y1_surface, y2_surface = (float(np.nanmean(w["surface_top"][:, mask])) for mask in (up, down))
    rho0 = w["config"]["fluid"]["density"]
    y1_piezometric, y2_piezometric = (piezometric_depth(states, rho0, dp, x[mask][0], x[mask][-1]) for mask in (up, down))
    # Belanger's balance with the measured momentum coefficients: beta1 q^2/y1 + g y1^2/2 = beta2 q^2/y + g y^2/2
    flux = beta1 * q_in ** 2 / y1 + 0.5 * G * y1 ** 2
    with_beta = max(np.roots([0.5 * G, 0.0, -flux, beta2 * q_in ** 2]).real)
    return {"y1": y1, "y2": y2, "q_in": q_in, "q_out": q_out, "froude": froude, "ratio": y2 / y1,
            "beta1": beta1, "beta2": beta2, "y2_with_beta": float(with_beta),
            "belanger": belanger_for(y1), "position": float(position.mean()),
            "y1_surface": y1_surface, "y2_surface": y2_surface, "ratio_surface": y2_surface / y1_surface,
            "belanger_surface": belanger_for(y1_surface),
            "y1_piezometric": y1_piezometric, "y2_piezometric": y2_piezometric,
            "ratio_piezometric": y2_piezometric / y1_piezometric,
            "belanger_piezometric": belanger_for(y1_piezometric),
            "position_range": float(position.max() - position.min()), "drift": float(slope * window),
            "profile_x": x, "profile": profiles.mean(axis=0)}


def run_jump(froude: float, out: Path, end: float, y1: float = 0.02, dp: float = 0.0025,
             length: float = 1.2, sound: float = 25.0, overrides: dict | None = None,
             toe: float = 0.3) -> tuple[dict, dict]:
    """The jump's measures and the run's cost; a run the guardrails stop is measured up to its last frame (cost
    "end" is then where it stopped, and "stopped" the reason)."""
    import time

    from taichi_sph.assemble import run_generated
    from taichi_sph.io.run_file import open_run
    from taichi_sph.simulation import SimulationError

    start = time.perf_counter()
    try:
        h5, cost = run_generated(case_text(froude, y1=y1, dp=dp, toe=toe, length=length, end=end, sound=sound), out,
                                  "jump.toml", overrides)
    except SimulationError as stop:
        h5 = out / "run.h5"
        with open_run(h5) as run:
            d = run.diagnostics()
        cost = {"wall": time.perf_counter() - start, "steps": int(d["step"][-1]), "particles": int(d["particle_count"][-1]),
                "end": float(d["time"][-1]), "stopped": str(stop)}
        print(f"stopped: {stop}", flush=True)
    return measure(h5), cost


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--froude", default="2,4,6")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--end", type=float, default=6.0)
    ap.add_argument("--y1", type=float, default=0.02, help="supercritical depth [m] (default 0.02)")
    ap.add_argument("--dp", type=float, default=0.0025, help="particle spacing [m] (default 0.0025)")
    ap.add_argument("--length", type=float, default=1.2, help="reach, inflow to tailwater [m] (default 1.2)")
    ap.add_argument("--toe", type=float, default=0.3,
                    help="where the start's jump begins, the supercritical reach before it [m] (default 0.3)")
    ap.add_argument("--sound", type=float, default=25.0, help="sound speed over the stream's speed (default 25)")
    ap.add_argument("--keep", help="folder to keep the runs in (default: a temporary one)")
    ap.add_argument("--set", default="", metavar="KEY=VALUE,...",
                    help='other case keys, e.g. numerics.shifting=fickian (comma-separated)')
    ap.add_argument("--history", type=float, default=0.0, metavar="SECONDS",
                    help="also print the jump's mean position over each interval of this length, the whole run")
    ap.add_argument("--run", help="measure this kept run folder (FOLDER/frF of --keep) instead of running one")
    ap.add_argument("--window", type=float, default=1.0, metavar="SECONDS",
                    help="--run: measure over the last SECONDS of the run (default 1)")
    args = ap.parse_args(argv)
    if args.run:
        h5 = Path(args.run) / "run.h5"
        if not h5.is_file():
            ap.error(f"--run: no run.h5 in {args.run}")
        _print_history(h5, args.history or 1.0)
        m = measure(h5, args.window)
        print(f"over the last {args.window:g} s: y1 {m['y1'] * 1e3:.2f} mm, y2 {m['y2'] * 1e3:.2f} mm, y2/y1 {m['ratio']:.3f} against Belanger's "
              f"{m['belanger']:.3f} ({100 * (m['ratio'] / m['belanger'] - 1):+.1f}%); surface "
              f"{100 * (m['ratio_surface'] / m['belanger_surface'] - 1):+.1f}%, piezometric "
              f"{100 * (m['ratio_piezometric'] / m['belanger_piezometric'] - 1):+.1f}%; jump at {m['position']:.3f} m, "
              f"moved {m['drift']:+.3f} m over them (the trend); q out / q in {m['q_out'] / m['q_in']:.3f}")
        return
    from taichi_sph.bench import _parse_overrides
    try:
        overrides = _parse_overrides(args.set) if args.set else {}
    except ValueError as error:
        ap.error(f"--set: {error}")
    from taichi_sph.runtime import ensure_taichi
    ensure_taichi(threads=args.threads)
    print("| Fr1 set | Fr1 measured | y1 [mm] | y2 [mm] | y2/y1 | Belanger | difference | beta1, beta2 | y2 with them [mm] | "
          "surface y1, y2 [mm] | their ratio against Belanger's | piezometric y1, y2 [mm] | their ratio against Belanger's | "
          "jump at x [m] | moved over the last 1 s [m] | q out / q in | particles | steps | wall [min] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.keep or tmp)
        for froude in (float(v) for v in args.froude.split(",")):
            m, cost = run_jump(froude, folder / f"fr{froude:g}", args.end, args.y1, args.dp, args.length,
                               args.sound, overrides, args.toe)
            print(f"| {froude:g} | {m['froude']:.3f} | {m['y1'] * 1000:.2f} | {m['y2'] * 1000:.2f} | {m['ratio']:.3f} | "
                  f"{m['belanger']:.3f} | {100 * (m['ratio'] / m['belanger'] - 1):+.1f}% | {m['beta1']:.3f}, {m['beta2']:.3f} | "
                  f"{m['y2_with_beta'] * 1000:.2f} | {m['y1_surface'] * 1000:.2f}, {m['y2_surface'] * 1000:.2f} | "
                  f"{100 * (m['ratio_surface'] / m['belanger_surface'] - 1):+.1f}% | "
                  f"{m['y1_piezometric'] * 1000:.2f}, {m['y2_piezometric'] * 1000:.2f} | "
                  f"{100 * (m['ratio_piezometric'] / m['belanger_piezometric'] - 1):+.1f}% | {m['position']:.3f} | "
                  f"{m['drift']:+.3f} | {m['q_out'] / m['q_in']:.3f} | {cost['particles']:,} | {cost['steps']:,} | "
                  f"{cost['wall'] / 60:.1f} |" + (f" stopped at {cost['end']:.2f} s" if "stopped" in cost else ""), flush=True)
            if args.history:
                _print_history(folder / f"fr{froude:g}" / "run.h5", args.history)


def _print_history(h5: Path, every: float) -> None:
    history = position_history(h5, every)
    print(f"jump position [m], mean (range) over each {every:g} s: " + ", ".join(
        f"{end - every:g}-{end:g} s {x:.3f} ({span:.3f})" for end, x, span, _ in history), flush=True)
    if any(math.isfinite(depth) for *_, depth in history):  # a tailgate (outflow.hold_jump_at) held it
        print(f"tailwater held [mm], mean over each {every:g} s: " + ", ".join(
            f"{end - every:g}-{end:g} s {depth * 1e3:.2f}" for end, _, _, depth in history), flush=True)


if __name__ == "__main__":
    main()

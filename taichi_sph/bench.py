"""Throughput benchmark on the CPU backend, and the headline dam-break run.

    python -m taichi_sph bench [--sizes 10k,40k,160k,640k] [--threads 1,2] [--precision f32,f64] [--integrator ...]
                               [--steps N] [--min-seconds S] [--repeats R] [--save FILE.json]
                               [--baseline FILE.json]
    python -m taichi_sph bench --headline [--threads 2]
    python -m taichi_sph bench --dimension 3 [--sizes 50k,200k,1M] [--reference-2d 200k] [...as above]

The throughput runs use the 2D dam break (cases/dam_break.toml) with the spacing chosen for the requested
number of fluid particles (the column is 1 m x 2 m: dp = sqrt(2 m^2 / N)). The column is given the
surge-front speed sqrt(2 g H) along x, so that particles move relative to their neighbour list (and to
the walls, at rest) about as fast as in the surge and the list is rebuilt about as often (its rebuild rate does not depend on the resolution: skin
and dt both scale with h). The column keeps its lattice, with 18 neighbours a particle against 21.6 in the
developed surge (t = 0.5 s of the headline run), so the pair passes cost less than there. Each configuration runs in a fresh process (Taichi's thread count and precision
are fixed per process); after a few warm-up steps (compilation, and the neighbour list's trial of its two
fills) it times every pass of `steps` steps, or more until `min_seconds` have passed (so that every size is timed
over a few seconds of a shared machine, not the smallest over a fraction of one), and
the writing of one HDF5 frame, amortised over the steps between the case's frames. The configurations run
in `repeats` rounds, each round every configuration once (so that a slow spell of a shared machine falls on
all of them alike); a configuration is reported by its median run, with the range of its throughput.

``--dimension 3`` runs the same column extruded along y into a 3D dam break: the 1 m x 2 m column and the
4 m x 3 m tank of the case, SPAN_3D = 0.5 m wide, with free-slip side walls (y_min, y_max) and the case's walls
elsewhere. The span is fixed (the same tank at every size, as in 2D) and the spacing follows the count: the
column is 1 m^3, so dp = (1 m^3 / N)^(1/3) (50k: 0.0271 m, 18 layers across the span; 1M: 0.0100 m, 50 layers).
Particle-steps count every particle, walls included; interactions are the fluid particles' pairs, neighbours
per fluid particle from the neighbour list at the start times fluid particle-steps, in 2D and 3D alike. The
2D dam break at ``--reference-2d`` fluid particles (default 200k, the 3D sizes' middle) runs in the same rounds,
so that the 3D interaction throughput is compared with a 2D figure of the same invocation.

The headline run is the case itself, cases/dam_break.toml at its own spacing, to t = 0.5 s with its output,
timed end to end, with its surge front compared with Martin & Moyce (1952) (tests/data/martin_moyce_1952.csv).

Targets and reference figures (what the throughput should reach, the headline's target time and the time of
another code) are not the package's: they are read from benchmarks/targets.toml, each with its source, when
the bench runs in the repository; without it the bench reports its measurements and no verdicts.
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .cli_parser import Parser, fail

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

# the case, the reference table and the targets, from the repository the command runs in (the package ships none)
DAM_BREAK = Path("cases") / "dam_break.toml"
MARTIN_MOYCE = Path("tests") / "data" / "martin_moyce_1952.csv"
TARGETS = Path("benchmarks") / "targets.toml"
SIZES = {"10k": 10_000, "40k": 40_000, "160k": 160_000, "640k": 640_000}
SIZES_3D = {"50k": 50_000, "200k": 200_000, "1M": 1_000_000}
SPAN_3D = 0.5  # [m] the 3D dam break's width along y: the 1 m x 2 m column becomes 1 m^3
PASSES = ("neighbours", "density", "pressure_and_walls", "turbulence", "forces", "integration", "output")
HEADLINE_END = 0.5  # [s] the headline run's end time
# each configuration is timed for at least this long, so that a size is not judged on a fraction of a second of
# a shared machine (windows that short measure slower); 640k particles take this long for 40 steps anyway
MIN_SECONDS = 3.0


def load_targets(path: Path = TARGETS) -> dict | None:
    """The targets and reference figures of ``path`` (benchmarks/targets.toml), None where it is absent."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        return None


def field_bytes(*objects) -> int:
    """Bytes held by the Taichi fields that are attributes of ``objects`` (the particle and grid storage)."""
    import taichi as ti

    total, seen = 0, set()
    for obj in objects:
        values = list(vars(obj).values())
        values += [v for d in values if isinstance(d, dict) for v in d.values()]  # e.g. Particles.previous_fields
        for value in values:
            if isinstance(value, ti.Field) and id(value) not in seen:
                seen.add(id(value))
                components = (getattr(value, "n", None) or 1) * (getattr(value, "m", None) or 1)
                total += math.prod(value.shape) * components * _dtype_bytes(value.dtype)
    return total


def dam_break_overrides(n_fluid: int, dimension: int = 2, case: Path = DAM_BREAK) -> dict:
    """The "section.key" values that give the dam break of ``case`` about ``n_fluid`` fluid particles: in 2D its
    spacing (the column is 1 m x 2 m: dp = sqrt(2 m^2 / N)); in 3D the case extruded along y by SPAN_3D with
    free-slip side walls, and the spacing that fills the column's volume with N particles."""
    if dimension == 2:
        return {"particles.spacing": math.sqrt(2.0 / n_fluid)}
    from .config import load

    plane = load(case)
    lower, upper, block = plane.domain.lower, plane.domain.upper, plane.fluid_blocks[0]
    volume = (block.upper[0] - block.lower[0]) * SPAN_3D * (block.upper[-1] - block.lower[-1])
    return {"particles.spacing": (volume / n_fluid) ** (1.0 / 3.0), "domain.dimension": 3,
            "domain.lower": [lower[0], 0.0, lower[-1]], "domain.upper": [upper[0], SPAN_3D, upper[-1]],
            "fluid_blocks[0].lower": [block.lower[0], 0.0, block.lower[-1]],
            "fluid_blocks[0].upper": [block.upper[0], SPAN_3D, block.upper[-1]],
            "walls.y_min": "free_slip", "walls.y_max": "free_slip"}


def _dtype_bytes(dtype) -> int:
    name = str(dtype)
    return {"i8": 1, "u8": 1, "i16": 2, "u16": 2, "i32": 4, "u32": 4, "f32": 4, "i64": 8, "u64": 8, "f64": 8}[name]


def _pass_timer(totals: dict):
    import taichi as ti

    def timer(name, kernel, *args):
        ti.sync()
        start = time.perf_counter()
        out = kernel(*args)
        ti.sync()
        totals[name] = totals.get(name, 0.0) + time.perf_counter() - start
        return out
    return timer


def measure(n_fluid: int, threads: int, precision: str, steps: int, warmup: int = 3, case: Path = DAM_BREAK,
            integrator: str | None = None, wait: str = "active", min_seconds: float = 0.0,
            overrides: dict | None = None, dimension: int = 2) -> dict:
    """One throughput configuration, in this process (see the module docstring); ``integrator`` None: the case's;
    ``overrides``: "section.key" values of a variant (``--against``); ``dimension`` 3: the case extruded along y
    (``dam_break_overrides``). Times ``steps`` steps, or more, whole steps, until ``min_seconds`` have passed."""
    from .runtime import ensure_taichi, keep_cores_awake

    ensure_taichi("cpu", threads, precision)
    import taichi as ti

    from .assemble import build_solver
    from .config import load
    from .io.hdf5 import HDF5Writer
    from .neighbours import FILLS

    config = load(case, dam_break_overrides(n_fluid, dimension, case) | {"numerics.precision": precision}
                  | ({"numerics.integrator": integrator} if integrator else {}) | (overrides or {}))
    spacing = config.particles.spacing
    derived, _, solver = build_solver(config)
    neighbours_mean, _ = solver.neighbour_statistics()
    velocity = solver.velocity.to_numpy()
    velocity[: solver.n_fluid, 0] = math.sqrt(2.0 * 9.81 * 2.0)  # the surge-front speed sqrt(2 g H)
    solver.velocity.from_numpy(velocity)
    cfl = config.time
    solver.compute_forces()
    reductions = solver.reductions()

    def advance():
        nonlocal reductions
        dt = solver.stable_dt(cfl.cfl, cfl.force_cfl, cfl.viscous_cfl, reductions)
        solver.step(dt)
        reductions = solver.reductions()
        return dt

    totals: dict[str, float] = {}
    # the cores kept awake from the warm-up on, as through a run's whole time loop
    with keep_cores_awake(threads, active=wait == "active"):
        done = 0
        # warm-up: compilation, and the list's trials of its two fills (each compiles, then is timed once)
        while done < warmup or solver.neighbours.builds <= 2 * len(FILLS):
            advance()
            done += 1
        solver.pass_timer = _pass_timer(totals)
        builds_before, refills_before = solver.neighbours.builds, solver.neighbours.refills
        ti.sync()
        start, cpu_start = time.perf_counter(), time.process_time()
        dts = []
        while len(dts) < steps or time.perf_counter() - start < min_seconds:
            dts.append(advance())
        ti.sync()
        seconds, cpu_seconds = time.perf_counter() - start, time.process_time() - cpu_start
    steps = len(dts)
    builds = solver.neighbours.builds - builds_before
    refills = solver.neighbours.refills - refills_before
    with tempfile.TemporaryDirectory() as tmp:  # one frame as the case writes it, amortised per step
        writer = HDF5Writer(Path(tmp) / "run.h5", {"case_name": "bench"})
        writer.write_frame(0, 0.0, 0, solver.state())  # compiles the copy-out kernels
        t0 = time.perf_counter()
        writer.write_frame(1, 0.0, 0, solver.state())
        frame_seconds = time.perf_counter() - t0
        writer.close()
    steps_per_frame = config.output.interval / statistics.median(dts)
    output = frame_seconds / steps_per_frame * steps
    totals["output"] = output
    seconds += output
    return {
        "n_fluid": solver.n_fluid, "n_wall": solver.n_wall, "n": solver.n, "dimension": config.dim,
        "threads": threads, "precision": precision,
        "integrator": config.numerics.integrator, "wait": wait,
        "spacing": spacing, "steps": steps, "seconds": seconds, "cpu_seconds": cpu_seconds, "step_ms": 1e3 * seconds / steps,
        "particle_steps_per_s": solver.n * steps / seconds,
        "interactions_per_s": solver.n_fluid * neighbours_mean * steps / seconds,
        "neighbours_mean": neighbours_mean, "list_builds": builds, "list_refills": refills,
        "neighbour_pool_used": solver.neighbours.most_used / solver.neighbours.pool,
        "pass_share": {k: totals.get(k, 0.0) / seconds for k in PASSES if k in totals},
        "bytes_per_particle": field_bytes(*solver.parts) / solver.n,
        "peak_rss_mb": _peak_rss_mb(),
        "dt": statistics.median(dts), "max_density_error": reductions["max_density_error"],
        "taichi_version": ".".join(map(str, ti.__version__)),
    }


def _peak_rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _run_worker(n_fluid, threads, precision, steps, integrator, wait, min_seconds=0.0, overrides=None,
                dimension=2) -> dict:
    cmd = [sys.executable, "-m", "taichi_sph.bench", "--worker",
           json.dumps([n_fluid, threads, precision, steps, integrator, wait, min_seconds, overrides, dimension])]
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0:
        last = (out.stderr.strip().splitlines() or ["(no output)"])[-1]
        where = "" if dimension == 2 else f" ({dimension}D)"
        raise RuntimeError(f"benchmark worker {n_fluid} particles{where}, {threads} threads, {precision} failed: {last}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _slower_middle(fastest_first: list[dict]) -> dict:
    """The median of runs ordered fastest first (of an even number, the slower middle one)."""
    return fastest_first[len(fastest_first) // 2]


def median_run(runs: list[dict]) -> dict:
    """The run of median throughput (of an even number, the slower middle one), with the range of all of them."""
    ordered = sorted(runs, key=lambda r: -r["particle_steps_per_s"])
    out = dict(_slower_middle(ordered))
    out["repeats"] = len(runs)
    out["throughput_range"] = [ordered[-1]["particle_steps_per_s"], ordered[0]["particle_steps_per_s"]]
    return out


def pool_line(results: list[dict]) -> str:
    """The neighbour list's pool: the most of it used at any build, and the timed builds that filled the whole
    list twice (neighbours.py: a few outgrown rows are filled again alone)."""
    parts = [f"{r['n_fluid']:,} {r['threads']}t {r['precision']}: {100 * r['neighbour_pool_used']:.0f}%, "
             f"{r['list_refills']}/{r['list_builds']}" for r in results if "neighbour_pool_used" in r]
    return "neighbour pool, most used; builds refilled / timed builds: " + ("; ".join(parts) or "-")


def _table(results: list[dict], baseline: list[dict] | None) -> list[str]:
    def key(r):
        return (r.get("dimension", 2), r["n_fluid"], r["threads"], r["precision"], r.get("integrator", "symplectic"))
    base = {key(r): r for r in baseline or []}
    head = "| fluid particles | all particles | threads | precision | integrator | step (ms) | M particle-steps/s | (range) | M interactions/s |" \
           " neighbours per particle | list builds / steps | bytes/particle | " + " | ".join(f"{k} %" for k in PASSES) + " |"
    if baseline is not None:
        head += " throughput / baseline |"
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in results:
        share = " | ".join(f"{100 * r['pass_share'][k]:.0f}%" if k in r["pass_share"] else "-" for k in PASSES)
        row = (f"| {r['n_fluid']:,} | {r['n']:,} | {r['threads']} | {r['precision']} | {r.get('integrator', 'symplectic')} | {r['step_ms']:.2f} | "
               f"{r['particle_steps_per_s'] / 1e6:.2f} | {_range(r)} | {r['interactions_per_s'] / 1e6:.1f} | {r['neighbours_mean']:.1f} | "
               f"{r['list_builds']}/{r['steps']} | {r['bytes_per_particle']:.0f} | {share} |")
        if baseline is not None:
            b = base.get(key(r))
            row += f" {r['particle_steps_per_s'] / b['particle_steps_per_s']:.2f} |" if b else " - |"
        lines.append(row)
    return lines


def _range(r: dict) -> str:
    lo, hi = r.get("throughput_range", [r["particle_steps_per_s"]] * 2)
    return f"{lo / 1e6:.2f}-{hi / 1e6:.2f} ({r.get('repeats', 1)} runs)"


def target_checks(results: list[dict], targets: dict | None) -> list[tuple[str, bool, str]]:
    """Each throughput target of ``targets`` (benchmarks/targets.toml, [throughput]) as (name, met, measured)."""
    checks = []
    goals = (targets or {}).get("throughput", {})
    flat_within, flat_from, bytes_f32, other_share = (
        goals.get(k) for k in ("flat_within", "flat_from_particles", "bytes_per_particle_f32", "other_pass_share"))
    groups: dict[tuple, list] = {}
    for r in results:
        if flat_from is not None and r["n_fluid"] >= 0.9 * flat_from:
            groups.setdefault((r["threads"], r["precision"], r.get("integrator", "symplectic")), []).append(r["particle_steps_per_s"])
    for (threads, precision, integrator), rates in sorted(groups.items()):
        if len(rates) > 1 and flat_within is not None:
            spread = 1.0 - min(rates) / max(rates)
            checks.append((f"throughput flat within {100 * flat_within:.0f}% from {flat_from / 1000:g}k up ({threads} threads, {precision}, {integrator})",
                           spread <= flat_within, f"slowest is {100 * spread:.0f}% below the fastest"))
    f32 = [r["bytes_per_particle"] for r in results if r["precision"] == "f32"]
    if f32 and bytes_f32 is not None:
        checks.append((f"memory under {bytes_f32} bytes per particle in f32", max(f32) < bytes_f32,
                       f"largest {max(f32):.0f} bytes"))
    worst = max(((v, k) for r in results for k, v in r["pass_share"].items() if k != "forces"), default=None)
    if worst and other_share is not None:
        checks.append((f"no pass but the forces above {100 * other_share:.0f}% of a step", worst[0] <= other_share,
                       f"largest: {worst[1]} {100 * worst[0]:.0f}%"))
    return checks


def target_checks_3d(results: list[dict], reference_2d: list[dict], targets: dict | None) -> list[tuple[str, bool, str]]:
    """Each 3D target of ``targets`` (benchmarks/targets.toml, [throughput_3d]) as (name, met, measured): the bytes
    per particle of ``results`` (3D) in f32, and for each thread count and precision the interaction throughput of
    the 3D size nearest (in fluid particles) to the 2D ``reference_2d`` of the same invocation, as a fraction of it."""
    checks = []
    goals = (targets or {}).get("throughput_3d", {})
    bytes_f32, ratio_goal = goals.get("bytes_per_particle_f32"), goals.get("interaction_ratio_to_2d")
    f32 = [r["bytes_per_particle"] for r in results if r["precision"] == "f32"]
    if f32 and bytes_f32 is not None:
        checks.append((f"memory under {bytes_f32} bytes per particle in f32 in 3D", max(f32) < bytes_f32,
                       f"largest {max(f32):.0f} bytes"))
    if ratio_goal is None:
        return checks
    for plane in reference_2d:
        alike = [r for r in results if (r["threads"], r["precision"], r.get("integrator", "symplectic"))
                 == (plane["threads"], plane["precision"], plane.get("integrator", "symplectic"))]
        if not alike:
            continue
        solid = min(alike, key=lambda r: abs(math.log(r["n_fluid"] / plane["n_fluid"])))
        ratio = solid["interactions_per_s"] / plane["interactions_per_s"]
        checks.append((f"3D interactions/s at least {ratio_goal:.2f} of 2D ({plane['threads']} threads, {plane['precision']}, "
                       f"{plane.get('integrator', 'symplectic')})", ratio >= ratio_goal,
                       f"{ratio:.2f}: {solid['interactions_per_s'] / 1e6:.1f} M/s at {solid['n_fluid']:,} fluid particles in 3D, "
                       f"{plane['interactions_per_s'] / 1e6:.1f} M/s at {plane['n_fluid']:,} in 2D"))
    return checks


def headline(threads: int, out_dir: Path | None = None, progress=print, integrator: str | None = None,
             wait: str = "active", overrides: dict | None = None) -> dict:
    """The 2D dam break of cases/dam_break.toml to t = 0.5 s, as a user runs it (``python -m
    taichi_sph cases/dam_break.toml --t-end 0.5``), timed; ``integrator`` None: the case's; ``overrides``:
    "section.key" values of a variant of the case (``--against``), None for the case as shipped."""
    from .runtime import ensure_taichi, keep_cores_awake

    ensure_taichi("cpu", threads, "f64")
    from .analysis.validation import dam_break_front
    from .assemble import assemble
    from .config import load

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(out_dir or tmp)
        config = load(DAM_BREAK, {"time.end": HEADLINE_END, "output.directory": str(out)}
                      | ({"numerics.integrator": integrator} if integrator else {}) | (overrides or {}))
        out.mkdir(parents=True, exist_ok=True)
        totals: dict[str, float] = {}
        start = time.perf_counter()
        sim, lines = assemble(config, out)
        setup = time.perf_counter() - start
        for line in lines:
            progress(line)
        sim.solver.pass_timer = _pass_timer(totals)
        with keep_cores_awake(threads, active=wait == "active"):
            summary = sim.run()
        wall = time.perf_counter() - start
        n = sim.solver.n
        front = None
        if MARTIN_MOYCE.exists():
            m = dam_break_front(out / "run.h5", MARTIN_MOYCE)
            front = [(float(t), float(e)) for t, e in zip(m["T"], m["relative"])]
    loop = summary.wall_seconds
    totals["output_and_loop"] = loop - sum(totals.values())
    return {"threads": threads, "integrator": config.numerics.integrator, "wait": wait,
            "spacing": config.particles.spacing,
            "wall_seconds": wall, "setup_seconds": setup, "loop_seconds": loop,
            "steps": summary.steps, "particles": n, "particle_steps_per_s": n * summary.steps / loop,
            "pass_seconds": totals, "front_relative_error": front}


def main(argv: list[str]) -> int:
    p = Parser(prog="python -m taichi_sph bench", description="Throughput benchmark (CPU backend) and the headline dam break.")
    p.add_argument("--sizes", default=None, help="fluid particle counts: 10k, 40k, 160k, 640k or numbers (default "
                   "10k,40k,160k,640k; 3D: 50k,200k,1M)")
    p.add_argument("--dimension", type=int, default=2, choices=(2, 3),
                   help=f"2: the dam break of the case; 3: the case extruded {SPAN_3D:g} m along y with free-slip side walls")
    p.add_argument("--reference-2d", default="200k", metavar="SIZE",
                   help="3D only: also time the 2D dam break at this many fluid particles in the same rounds, for the "
                        "ratio of interaction throughputs (default 200k; none: leave it out)")
    p.add_argument("--threads", default=None, help="comma-separated thread counts (default 1,2; headline: 2)")
    p.add_argument("--precision", default="f32,f64", help="f32, f64 or both")
    p.add_argument("--integrator", help="symplectic, verlet or symplectic,verlet (default: the case's)")
    p.add_argument("--wait", default="active", choices=("active", "passive"),
                   help="as for a run, but active by default here (a run's default is passive): active keeps the "
                        "threads' cores awake, passive lets them idle; the output says which")
    p.add_argument("--steps", type=int, default=40, help="timed steps per configuration, at least (default 40)")
    p.add_argument("--min-seconds", type=float, default=MIN_SECONDS,
                   help=f"time each configuration for at least this long, in whole steps (default {MIN_SECONDS:g})")
    p.add_argument("--repeats", type=int, default=None,
                   help="rounds of all configurations, each reported by its median run (default 3; headline: 1)")
    p.add_argument("--save", metavar="FILE.json", help="write the results, to compare later runs against")
    p.add_argument("--baseline", metavar="FILE.json", help="print each throughput as a ratio to this saved run")
    p.add_argument("--headline", action="store_true", help="run the headline dam break (cases/dam_break.toml to t = 0.5 s) instead")
    p.add_argument("--against", metavar="KEY=VALUE[,KEY=VALUE]",
                   help="also time this variant of the case (e.g. fluid.sound_speed=200), each round the case and "
                        "the variant back to back, and print the ratio of their wall times (headline) or throughputs")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        n_fluid, threads, precision, steps, integrator, wait, min_seconds, overrides, dimension = json.loads(args.worker)
        print(json.dumps(measure(n_fluid, threads, precision, steps, integrator=integrator, wait=wait,
                                 min_seconds=min_seconds, overrides=overrides, dimension=dimension)))
        return 0
    if args.steps < 5:
        return fail("--steps must be at least 5")
    if not 0.0 <= args.min_seconds <= 600.0:
        return fail("--min-seconds must be between 0 and 600")
    repeats = args.repeats if args.repeats is not None else (1 if args.headline else 3)
    if repeats < 1:
        return fail("--repeats must be at least 1")
    baseline = None
    if args.baseline:
        try:
            baseline = json.loads(Path(args.baseline).read_text())["results"]
        except (OSError, ValueError, KeyError) as exc:
            return fail(f"cannot read the baseline {args.baseline}: {exc}")
    try:
        threads = [int(t) for t in (args.threads or ("2" if args.headline else "1,2")).split(",")]
    except ValueError:
        return fail(f"--threads: {args.threads!r} is not a list of integers")
    if any(t < 1 for t in threads):
        return fail("--threads: thread counts must be at least 1")
    if args.headline and args.dimension != 2:
        return fail("--headline is the 2D case as shipped; it has no --dimension 3")
    names = SIZES if args.dimension == 2 else SIZES_3D
    sizes = []
    for item in (args.sizes or ",".join(names)).split(","):
        try:
            sizes.append(_size(item))
        except ValueError:
            return fail(f"--sizes: {item.strip()!r} is not {', '.join(names)} or a number")
    reference_2d = []
    if args.dimension == 3 and args.reference_2d.strip().lower() != "none":
        try:
            reference_2d = [_size(args.reference_2d)]
        except ValueError:
            return fail(f"--reference-2d: {args.reference_2d!r} is not {', '.join(SIZES)}, a number or none")
    if any(n < 1 for n in sizes + reference_2d):
        return fail("--sizes, --reference-2d: particle counts must be at least 1")
    precisions = [x.strip() for x in args.precision.split(",")]
    if any(x not in ("f32", "f64") for x in precisions):
        return fail(f"--precision: {args.precision!r} must be f32, f64 or f32,f64")
    integrators = [x.strip() for x in args.integrator.split(",")] if args.integrator else [None]
    if args.integrator and any(x not in ("symplectic", "verlet") for x in integrators):
        return fail(f"--integrator: {args.integrator!r} must be symplectic, verlet or symplectic,verlet")
    if not DAM_BREAK.exists():
        return fail(f"{DAM_BREAK} not found: run the benchmark from the repository's root folder")
    against = None
    if args.against:
        try:
            against = _parse_overrides(args.against)
        except ValueError as exc:
            return fail(f"--against: {exc}")
    if args.headline:
        return _headline_report(threads[0], integrators[0], args.wait, repeats, against)
    # the 2D reference of a 3D bench first in each round, then the configurations of the requested dimension
    configs = ([(n, t, pr, ig, 2) for n in reference_2d for t in threads for pr in precisions for ig in integrators]
               + [(n, t, pr, ig, args.dimension) for n in sizes for t in threads for pr in precisions for ig in integrators])
    variants = [None] + ([against] if against else [])  # each configuration, then its variant, back to back
    runs: list[list[list[dict]]] = [[[] for _ in configs] for _ in variants]
    for round_ in range(repeats):
        for k, (n, t, pr, ig, dim) in enumerate(configs):
            for v, overrides in enumerate(variants):
                print(f"[{round_ * len(configs) + k + 1}/{repeats * len(configs)}] {n:,} fluid particles"
                      f"{'' if args.dimension == 2 else f' ({dim}D)'}, {t} thread(s), "
                      f"{pr}{', ' + ig if ig else ''}{', the variant' if overrides else ''} ...", file=sys.stderr, flush=True)
                try:
                    runs[v][k].append(_run_worker(n, t, pr, args.steps, ig, args.wait, args.min_seconds, overrides, dim))
                except RuntimeError as exc:
                    return fail(str(exc), status=1)
    medians = [median_run(r) for r in runs[0]]
    plane = medians[: len(configs) - len(sizes) * len(threads) * len(precisions) * len(integrators)]
    results = medians[len(plane):]
    print(f"{args.wait} wait between parallel loops (--wait; a run's default is passive)")
    if args.dimension == 3:
        spacings = {r["n_fluid"]: r["spacing"] for r in results}
        print(f"3D dam break: the case's column extruded {SPAN_3D:g} m along y, free-slip side walls; dp = (column volume / N)^(1/3): "
              + ", ".join(f"{n:,} fluid particles at dp = {dp:.4f} m" for n, dp in spacings.items()))
    for line in _table(results, baseline):
        print(line)
    print(pool_line(results))
    if plane:
        print("the 2D dam break, in the same rounds (the reference of the 3D targets):")
        for line in _table(plane, baseline):
            print(line)
    if against:
        variant = [median_run(r) for r in runs[1]]
        print(f"the variant {args.against}, run after each configuration above; throughput / the case's:")
        for line in _table(variant, results):
            print(line)
    checks = (target_checks(results, load_targets()) if args.dimension == 2
              else target_checks_3d(results, plane, load_targets()))
    for name, met, measured in checks:
        print(f"{'met    ' if met else 'NOT met'}  {name}: {measured}")
    if args.save:
        Path(args.save).write_text(json.dumps({"machine": _machine(), "results": plane + results}, indent=1))
        print(f"saved to {args.save}")
    return 0


def _size(item: str) -> int:
    """A fluid particle count: a name of SIZES or SIZES_3D, or a number (ValueError otherwise)."""
    item = item.strip()
    return (SIZES | SIZES_3D)[item] if item in SIZES | SIZES_3D else int(float(item))


def _parse_overrides(text: str) -> dict:
    """``"fluid.max_velocity=10,time.cfl=0.2"`` -> {"fluid.max_velocity": 10.0, "time.cfl": 0.2} (numbers, else strings)."""
    out = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        if not sep or "." not in name.strip():
            raise ValueError(f"{item!r} is not SECTION.KEY=VALUE")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            out[name.strip()] = value.strip()
    return out


def _headline_report(threads: int, integrator: str | None, wait: str, repeats: int = 1,
                     against: dict | None = None) -> int:
    runs, variant_runs = [], []
    say = lambda line: print(line, file=sys.stderr)  # noqa: E731
    for k in range(repeats):
        if repeats > 1 or against:
            print(f"[{k + 1}/{repeats}] headline dam break ...", file=sys.stderr, flush=True)
        runs.append(headline(threads, progress=say, integrator=integrator, wait=wait))
        if against:
            print(f"[{k + 1}/{repeats}] the variant {against} ...", file=sys.stderr, flush=True)
            variant_runs.append(headline(threads, progress=say, integrator=integrator, wait=wait, overrides=against))
    ratios = sorted(a["wall_seconds"] / b["wall_seconds"] for a, b in zip(runs, variant_runs))  # each pair
    runs.sort(key=lambda r: r["wall_seconds"])
    r = _slower_middle(runs)
    print(f"headline dam break, dx = {r['spacing']:g} m, t = 0 to {HEADLINE_END} s, {threads} thread(s), {r['particles']:,} particles, "
          f"{r['integrator']} integrator, {wait} wait{f', median of {repeats} runs' if repeats > 1 else ''}:")
    print(f"  wall time {r['wall_seconds']:.1f} s (set-up {r['setup_seconds']:.1f} s, time loop {r['loop_seconds']:.1f} s), "
          f"{r['steps']:,} steps, {r['particle_steps_per_s'] / 1e6:.2f} M particle-steps/s")
    if repeats > 1:
        print("  every run: " + ", ".join(f"{x['wall_seconds']:.1f} s" for x in runs))
    goals = (load_targets() or {}).get("headline", {})
    if "target_seconds" in goals:
        target = goals["target_seconds"]
        print(f"  target {target:g} s: {'met' if r['wall_seconds'] <= target else 'NOT met'} ({TARGETS})")
    if "reference_seconds" in goals:
        reference = goals["reference_seconds"]
        print(f"  {reference / r['wall_seconds']:.2f}x the speed of {goals.get('reference', 'the reference')} "
              f"({reference:g} s, {TARGETS})")
    loop = r["loop_seconds"]
    print("  where the time goes: " + ", ".join(f"{k} {v:.1f} s ({100 * v / loop:.0f}%)"
                                                for k, v in sorted(r["pass_seconds"].items(), key=lambda kv: -kv[1])))
    if r["front_relative_error"]:
        print("  surge front vs Martin & Moyce (1952): " + ", ".join(f"T = {t:.2f}: {100 * e:+.0f}%"
                                                                  for t, e in r["front_relative_error"]))
    if against:
        variant_runs.sort(key=lambda x: x["wall_seconds"])
        v = _slower_middle(variant_runs)
        print(f"  the variant {', '.join(f'{k} = {x:g}' if isinstance(x, float) else f'{k} = {x}' for k, x in against.items())}: "
              f"wall time {v['wall_seconds']:.1f} s, {v['steps']:,} steps; the case takes "
              f"{r['wall_seconds'] / v['wall_seconds']:.2f}x its time (medians; pairs run back to back: "
              + ", ".join(f"{x:.2f}" for x in ratios) + ")")
    return 0


def _machine() -> dict:
    import os
    import platform

    return {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(), "python": platform.python_version()}


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))

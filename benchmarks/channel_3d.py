"""The rough-bed channel in 3D against 2D at the same spacing: both closures, the force balance, the velocity
profile and the stresses.

    python benchmarks/channel_3d.py [--dp 0.005] [--closure mixing_length,smagorinsky] [--threads 1]
                                    [--bed-repulsion] [--shifting] [--averaging 4] [--set KEY=VALUE,...]
                                    [--out /tmp/channel_3d] [--json FILE]

For each closure it runs the 2D case (cases/nichols.toml, cases/nichols_smagorinsky.toml) and its 3D twin, the same
case extruded along y over a span of H and periodic in y (`extrude`, written into --out), both at --dp, each to its
own end (the mixing-length runs stop when their statistics are
complete; the Smagorinsky runs average over the fixed window 5-9 s), with any --set keys in both, and compares their statistics
(taichi_sph.analysis.channel.checks):

- the force balance (drag + wall friction) / (rho g S0 H) of each, and the 3D one over the 2D one;
- the bulk velocity, 3D over 2D;
- the rms over the bins above the roughness zone of u_3D - u_2D, in units of u*;
- the modelled stress and the resolved Reynolds stress -<u'w'> at mid-depth against g S0 (H - z), the stress
  uniform flow must carry: whether resolved 3D motion carries what the model does not;
- the stress the pressure's pair forces carry across the top of the roughness zone, and the largest above it
  (/ u*^2, docs/channel.md#what-carries-the-stress), in 2D and in 3D;
- each run's rms departure above the zone from the closure's own 1D equilibrium (taichi_sph.equilibrium at the
  run's depth and dp) / u*, and that equilibrium's bulk velocity: which of the two is nearer the model's exact
  uniform flow.
Runs go to --out (default a folder under /tmp), never into the repository.
"""
from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from taichi_sph.analysis import channel  # noqa: E402

# the even arrangement (docs/three_d.md#with-an-even-arrangement-3d-reproduces-2d)
SHIFTING = "numerics.density_relaxation=kernel_sum,numerics.shifting=fickian,numerics.shifting_velocity=kept"
CASES = {"mixing_length": ROOT / "cases" / "nichols.toml", "smagorinsky": ROOT / "cases" / "nichols_smagorinsky.toml"}


def extrude(text: str, span: float = 0.05) -> str:
    """A 2D channel case (x, z; periodic in x) as a 3D case: the vectors get a y component (0 at lower corners,
    ``span`` at upper corners, 0 in velocities and gravity vectors), domain.dimension = 3 and y periodic. The
    comments before [case] are dropped."""
    body = text[text.index("[case]"):]
    body = body.replace("[domain]\n", "[domain]\ndimension = 3\n", 1)
    body = re.sub(r"^(lower\s*=\s*)\[([^,\]]+),\s*([^,\]]+)\]", r"\1[\2, 0.0, \3]", body, flags=re.M)
    body = re.sub(r"^(upper\s*=\s*)\[([^,\]]+),\s*([^,\]]+)\]", lambda m: f"{m[1]}[{m[2]}, {span:g}, {m[3]}]", body,
                  flags=re.M)
    body = body.replace('periodic = ["x"]', 'periodic = ["x", "y"]', 1)
    return body


def set_keys(text: str, values: dict) -> str:
    """The case text with each SECTION.KEY = value of ``values`` set: replaced where the key is already in its
    table, added under the table's header where it is not, and in a new table at the end where the case has no
    such table. Numbers, true and false are written bare, other strings quoted."""
    for name, value in values.items():
        section, key = name.rsplit(".", 1)
        literal = f"{value:g}" if isinstance(value, float) else value if value in ("true", "false") else json.dumps(value)
        header = re.search(rf"^\[{re.escape(section)}\]\s*$", text, flags=re.M)
        if header is None:
            text = text.rstrip("\n") + f"\n\n[{section}]\n{key} = {literal}\n"
            continue
        following = re.search(r"^\[", text[header.end():], flags=re.M)
        end = header.end() + (following.start() if following else len(text) - header.end())
        table = text[header.end():end]
        line = re.compile(rf"^{re.escape(key)}\s*=.*$", flags=re.M)
        table = line.sub(f"{key} = {literal}", table, count=1) if line.search(table) \
            else f"\n{key} = {literal}" + table
        text = text[:header.end()] + table + text[end:]
    return text


def run(case: Path, out: Path, dp: float, threads: int) -> tuple[float, str | None]:
    """(wall time, None), or (wall time, the error line) where the run stopped (e.g. a guardrail)."""
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "taichi_sph", str(case), "--dp", str(dp), "--threads", str(threads),
                           "--out", str(out), "--overwrite", "--quiet"], cwd=ROOT, capture_output=True, text=True)
    error = done.stderr.strip().splitlines()[-1] if done.returncode != 0 and done.stderr.strip() else None
    return time.perf_counter() - start, (error or f"exit status {done.returncode}") if done.returncode else None


def has_statistics(run_dir: Path) -> bool:
    import h5py

    path = run_dir / "run.h5"
    if not path.exists():
        return False
    with h5py.File(path, "r") as f:
        return "statistics" in f


def lowest_particle(run_dir: Path) -> dict:
    """The lowest fluid particle above the bed's face [mm] at each whole second of the run's frames, and over all."""
    from taichi_sph.io.run_file import frames

    out, lowest = {}, math.inf
    for t, state in frames(run_dir / "run.h5", fluid_only=True):
        z = 1000.0 * float(state["position"][:, -1].min())
        lowest = min(lowest, z)
        if abs(t - round(t)) < 1e-9:
            out[int(round(t))] = round(z, 2)
    return {"by_second": out, "lowest": round(lowest, 2)}


def compare(run_2d: Path, run_3d: Path) -> dict:
    """The checks of both runs and their differences (see the module docstring)."""
    stats = {k: channel.load_statistics(p) for k, p in (("2d", run_2d), ("3d", run_3d))}
    runs = {"2d": run_2d, "3d": run_3d}
    checks = {k: channel.checks(s, channel.closure_model(runs[k])) for k, s in stats.items()}
    p2, p3 = stats["2d"]["profiles"], stats["3d"]["profiles"]
    s = stats["2d"]["scalars"]
    z, depth, rd = p2["z"], s["depth"], s["zone_thickness"]
    u_star = math.sqrt(s["g_x"] * depth)
    n = min(len(z), len(p3["z"]))
    above = channel.bins_above_zone(z[:n], rd, depth) & np.isfinite(p2["u"][:n]) & np.isfinite(p3["u"][:n])
    gap = (p3["u"][:n] - p2["u"][:n])[above] / u_star
    out = {"profile_rms_difference_u_star": float(np.sqrt(np.mean(gap ** 2))),
           "profile_max_difference_u_star": float(np.abs(gap).max()),
           "bulk_velocity_ratio": checks["3d"]["bulk_velocity_m_s"] / checks["2d"]["bulk_velocity_m_s"],
           "force_balance_ratio": checks["3d"]["force_balance"] / checks["2d"]["force_balance"]}
    for k, st in stats.items():
        p, sc = st["profiles"], st["scalars"]
        mid = int(np.argmin(np.abs(p["z"] - 0.5 * sc["depth"])))
        required = sc["g_x"] * (sc["depth"] - p["z"][mid])
        out[k] = {"force_balance": checks[k]["force_balance"], "bulk_velocity_m_s": checks[k]["bulk_velocity_m_s"],
                  "bulk_velocity_ci95_m_s": float(sc.get("bulk_velocity_ci95", math.nan)), "depth_m": sc["depth"], "model_stress_vs_required_mid": float(p["model_stress"][mid] / required),
                  "reynolds_stress_vs_required_mid": float(p["reynolds_stress"][mid] / required),
                  "kappa_fit": checks[k]["kappa_fit"], "samples": sc["samples"],
                  "pressure_stress_zone_top": checks[k]["pressure_stress_zone_top"],
                  "pressure_stress_max_above": checks[k]["pressure_stress_max_above"],
                  "equilibrium_rms_deviation": checks[k]["equilibrium_rms_deviation"],
                  "equilibrium_max_deviation": checks[k]["equilibrium_max_deviation"],
                  "bulk_velocity_equilibrium_m_s": checks[k]["bulk_velocity_equilibrium_m_s"]}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dp", type=float, default=0.005)
    ap.add_argument("--closure", default="mixing_length,smagorinsky")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--span", type=float, default=0.05, help="the 3D span [m], a whole number of spacings (default H)")
    ap.add_argument("--max-velocity", type=float, default=None,
                    help="fluid.max_velocity of both runs (c0 = 10 x it); default each case's own")
    ap.add_argument("--bed-repulsion", action="store_true",
                    help="fluid.bed_repulsion = true in both runs (the cases use the hydrostatic split)")
    ap.add_argument("--averaging", type=float, default=None,
                    help="statistics.averaging_time of every run [s] (default each case's: 4 s)")
    ap.add_argument("--shifting", action="store_true",
                    help="in both runs the kernel-sum density relaxation and Fickian shifting that keeps each particle's "
                         "velocity (the --set of SHIFTING)")
    ap.add_argument("--set", default="", metavar="KEY=VALUE,...",
                    help="other case keys for both runs of every closure, e.g. numerics.shifting=fickian")
    ap.add_argument("--compare-only", action="store_true", help="compare the runs already in --out")
    args = ap.parse_args(argv)
    from taichi_sph.bench import _parse_overrides
    try:
        text = ",".join(filter(None, [SHIFTING if args.shifting else "", args.set]))
        extra = _parse_overrides(text) if text else {}
    except ValueError as error:
        ap.error(f"--set: {error}")
    options = {}
    if args.max_velocity is not None:
        options["fluid.max_velocity"] = args.max_velocity
    if args.averaging is not None:
        options["statistics.averaging_time"] = args.averaging
    if args.bed_repulsion:
        options["fluid.bed_repulsion"] = "true"
    out = args.out or Path(tempfile.mkdtemp(prefix="channel_3d_"))
    results = {}
    for closure in args.closure.split(","):
        text = set_keys(CASES[closure].read_text(), options | extra)
        out.mkdir(parents=True, exist_ok=True)
        case_2d, case_3d = out / f"{CASES[closure].stem}.toml", out / f"{CASES[closure].stem}_3d.toml"
        case_2d.write_text(text)
        case_3d.write_text(extrude(text, args.span))
        runs = {"2d": out / f"{closure}_2d", "3d": out / f"{closure}_3d"}
        wall, stopped = {}, {}
        for k, case in (("2d", case_2d), ("3d", case_3d)):
            if not args.compare_only:
                wall[k], error = run(case, runs[k], args.dp, args.threads)
                if error:
                    stopped[k] = error
            low = lowest_particle(runs[k])
            print(f"{closure} {k}: {wall.get(k, math.nan):.0f} s; lowest fluid particle above the bed's face [mm] at "
                  f"t = 0, 1, 2, ... s: {list(low['by_second'].values())}, lowest {low['lowest']}"
                  + (f"; stopped: {stopped[k]}" if k in stopped else ""), flush=True)
        if stopped or not all(has_statistics(r) for r in runs.values()):
            print(f"{closure}: no comparison (a run stopped before its statistics)")
            continue
        results[closure] = compare(runs["2d"], runs["3d"]) | {"wall_s": wall, "dp": args.dp}
    if not results:
        return 1
    print(f"\n{'':32s}" + "".join(f"{c:>28s}" for c in results))
    rows = [("force balance 2D / 3D", lambda r: f"{r['2d']['force_balance']:.3f} / {r['3d']['force_balance']:.3f}"),
            ("bulk velocity 2D / 3D [m/s]", lambda r: f"{r['2d']['bulk_velocity_m_s']:.4f} / {r['3d']['bulk_velocity_m_s']:.4f}"),
            ("bulk velocity 95% 2D / 3D [m/s]", lambda r: f"{r['2d']['bulk_velocity_ci95_m_s']:.4f} / {r['3d']['bulk_velocity_ci95_m_s']:.4f}"),
            ("U 3D / U 2D", lambda r: f"{r['bulk_velocity_ratio']:.3f}"),
            ("u 3D - u 2D, rms / max [u*]", lambda r: f"{r['profile_rms_difference_u_star']:.3f} / {r['profile_max_difference_u_star']:.3f}"),
            ("model stress mid, 2D / 3D", lambda r: f"{r['2d']['model_stress_vs_required_mid']:.3f} / {r['3d']['model_stress_vs_required_mid']:.3f}"),
            ("-<u'w'> mid, 2D / 3D", lambda r: f"{r['2d']['reynolds_stress_vs_required_mid']:.3f} / {r['3d']['reynolds_stress_vs_required_mid']:.3f}"),
            ("u - u_1D rms, 2D / 3D [u*]", lambda r: f"{r['2d']['equilibrium_rms_deviation']:.3f} / {r['3d']['equilibrium_rms_deviation']:.3f}"),
            ("U_1D [m/s]", lambda r: f"{r['2d']['bulk_velocity_equilibrium_m_s']:.4f} / {r['3d']['bulk_velocity_equilibrium_m_s']:.4f}"),
            ("pressure stress zone top [u*^2]", lambda r: f"{r['2d']['pressure_stress_zone_top']:.3f} / {r['3d']['pressure_stress_zone_top']:.3f}"),
            ("largest above it, 2D / 3D", lambda r: f"{r['2d']['pressure_stress_max_above']:.3f} / {r['3d']['pressure_stress_max_above']:.3f}")]
    for label, cell in rows:
        print(f"{label:32s}" + "".join(f"{cell(r):>28s}" for r in results.values()))
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Continue one run of a study from its last frame into a new folder, averaging over a later window.

    python benchmarks/continue_study_run.py STUDY.toml LABEL OUT --end T --start T0 [--averaging A]
        [--set KEY=VALUE ...] [--source RUN] [--threads 1]

A channel run from rest has to be averaged once its flow is steady, and the closure's own flow from rest
(`closure_window_deviation`, docs/channel.md) says when that is: over 22-30 s, the window of the 30 s study runs,
the case's closure is still 0.074-0.077 u* from its equilibrium; by 38 s it is within 0.005 u*. This script
takes the run of STUDY.toml labelled LABEL (its folder under the study's output, run001, run002, ... in the
order of its variants), copies its run.h5 into OUT and continues it from its last complete frame to --end with
fresh statistics from --start for --averaging seconds (default --end minus --start): the same case keys as the
study's run, so the continued run is the one the study would have made with a later end and window, less the
restart (the integrator starts afresh at the frame). --set KEY=VALUE (a JSON value, else a number, else text)
changes a case key from the frame on, e.g. bed_drag.area="layer" to take another option on from a steady
state; the run file keeps the keys it was started with. --source RUN continues another folder's run of the same
variant instead (one this script wrote, to continue it again). OUT must not exist. Then read OUT as any channel run, e.g.
`python -m taichi_sph profiles OUT`.
"""
from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("study", type=Path)
    ap.add_argument("label", help="the variant's label in the study file")
    ap.add_argument("out", type=Path, help="new folder for the continued run")
    ap.add_argument("--end", type=float, required=True, help="end time [s]")
    ap.add_argument("--start", type=float, required=True, help="start of the averaging [s]")
    ap.add_argument("--averaging", type=float, default=None, help="averaging time [s] (default end - start)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a case key from the frame on")
    ap.add_argument("--source", type=Path, default=None, help="continue this run folder (default the study's)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    from taichi_sph.cli_parser import key_value

    changed = dict(key_value(item) for item in args.set)
    from taichi_sph.config import ConfigError, parse
    from taichi_sph.io.run_file import RunFileError, open_run
    from taichi_sph.study import load_study

    try:
        study = load_study(args.study)
    except ConfigError as error:
        print(f"continue_study_run.py: {error}", file=sys.stderr)
        return 2
    runs = [r for r in study.runs if r.label == args.label]
    if not runs:
        labels = ", ".join(repr(r.label) for r in study.runs)
        print(f"continue_study_run.py: {args.study}: no variant labelled {args.label!r} (there are {labels})",
              file=sys.stderr)
        return 2
    run = runs[0]
    source = (args.source or Path(run.overrides["output.directory"])) / "run.h5"
    if args.out.exists():
        print(f"continue_study_run.py: {args.out} exists; give a new folder", file=sys.stderr)
        return 2
    averaging = args.end - args.start if args.averaging is None else args.averaging
    overrides = run.overrides | changed | {"time.end": args.end, "statistics.start_time": args.start,
                                 "statistics.averaging_time": averaging, "output.directory": str(args.out)}
    try:
        config = parse(study.case_text, study.case_path, overrides)
        with open_run(source) as f:
            index, state, _ = f.last_complete_frame()
    except (ConfigError, RunFileError) as error:
        print(f"continue_study_run.py: {error}", file=sys.stderr)
        return 2
    if state["time"] >= args.start:
        print(f"continue_study_run.py: {source} ends at t = {state['time']:g} s, after --start {args.start:g} s",
              file=sys.stderr)
        return 2
    from taichi_sph.runtime import ensure_taichi

    ensure_taichi("cpu", args.threads, config.numerics.precision)
    from taichi_sph.assemble import assemble

    args.out.mkdir(parents=True)
    shutil.copy(source, args.out / "run.h5")
    sim, info = assemble(config, args.out, restart=(index, state))
    print("\n".join(info), flush=True)
    summary = sim.run()
    print(f"done: t = {summary.end_time:g} s, {summary.steps} steps in {summary.wall_seconds:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Run the validation cases at the test settings and print the validation table of
docs/validation.md (the requirements are the ones tests/test_physics.py asserts).

    python benchmarks/validation_report.py [--out runs/validation]
"""
import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from helpers import CASES, DATA  # noqa: E402
from test_physics import SETTINGS  # noqa: E402

from taichi_sph.analysis import validation  # noqa: E402
from taichi_sph.assemble import assemble  # noqa: E402
from taichi_sph.config import load  # noqa: E402
from taichi_sph.runtime import ensure_taichi  # noqa: E402


def run(name, out):
    config = load(CASES / f"{name}.toml", dict(SETTINGS[name], **{"output.directory": str(out / name)}))
    (out / name).mkdir(parents=True, exist_ok=True)
    sim, _ = assemble(config, out / name)
    start = time.perf_counter()
    summary = sim.run()
    return out / name / "run.h5", time.perf_counter() - start, summary.steps, sim.solver.n


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", default="runs/validation")
    args = parser.parse_args()
    out = Path(args.out)
    ensure_taichi("cpu", None, "f64")
    rows = []
    h5, wall, steps, n = run("hydrostatic", out)
    m = validation.hydrostatic(h5, 4.0, 4.0)
    rows.append(("hydrostatic tank, dp = 20 mm, t = 4-5 s (renormalised gradient, compressed lattice)",
                 "p within 0.5% of rho0 g H of the weight of the water above, at every depth; drift < 0.2 dp/s",
                 f"largest binned error {100 * m['pressure_error_max']:.2f}%, interior gradient {m['gradient_ratio']:.4f} "
                 f"rho0 g; drift {m['drift_in_dp_per_s']:.3f} dp/s", wall, steps, n))
    h5, wall, steps, n = run("poiseuille", out)
    m = validation.poiseuille(h5, 1e-4, 1e-6, 1e-3)
    rows.append(("Poiseuille, 20 particles across, t = 1 s (corrected viscous operator)",
                 "L2 within 1% of the series solution at every frame; centre within 1%",
                 f"max {100 * m['l2_error_max']:.2f}%, steady {100 * m['l2_error_steady']:.2f}%; centre "
                 f"{100 * m['centre_error']:+.2f}%", wall, steps, n))
    h5, wall, steps, n = run("open_channel_laminar", out)
    m = validation.film(h5, 1e-3, 0.4)
    rows.append(("laminar film, 20 particles deep, t = 0.4-0.6 s (corrected viscous operator)",
                 "L2 within 1% of g sin(theta)/(2 nu) z (2H - z); top row within 1%",
                 f"max {100 * m['l2_error_max']:.2f}% over {m['frames']} frames; top row {100 * m['surface_error']:+.2f}%",
                 wall, steps, n))
    h5, wall, steps, n = run("dam_break", out)
    m = validation.dam_break_front(h5, DATA / "martin_moyce_1952.csv")
    rows.append(("dam break as shipped, dx = a/50, to the wall impact",  # what test_dam_break_front_and_mass asserts
                 "with one release delay of the experiment fitted (0.15 <= dT <= 0.30), every measured point of "
                 "Martin & Moyce (1952) within 5%; the raw lead reported",
                 f"dT = {m['release_delay_T']:.3f}, largest error with it {100 * m['residual_max']:.2f}%; raw lead "
                 f"{100 * m['raw_lead_mean']:+.1f}% ({100 * m['raw_lead_min']:+.1f} to {100 * m['raw_lead_max']:+.1f}%)",
                 wall, steps, n))
    print("| case | requirement | measured | wall time | steps | particles |")
    print("|---|---|---|---|---|---|")
    for case, req, meas, wall, steps, n in rows:
        print(f"| {case} | {req} | {meas} | {wall:.1f} s | {steps} | {n} |")


if __name__ == "__main__":
    main()

"""The corrected operators against the default ones, each option on and off, on the validation cases at their
shipped values and off them (docs/physics.md, "Corrected operators").

    python benchmarks/operators.py [--threads 1] [--only hydrostatic,poiseuille,film] [--out runs/operators]

Still water: the largest depth-binned error of the pressure against the weight of the water above each
particle (analysis.validation.hydrostatic), in % of rho0 g H, and the largest drift speed over the last second.
Poiseuille: L2 error against the series solution at the last frame and the centre velocity's error. Film: the
largest L2 error over the frames after it settled and the top row's velocity error. Each row is one run; what each
option costs in time is measured by the studies (cases/studies/*_operators.toml) and by
``python -m taichi_sph bench --against``.
"""
import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from taichi_sph.analysis import validation  # noqa: E402
from taichi_sph.assemble import assemble  # noqa: E402
from taichi_sph.config import load  # noqa: E402
from taichi_sph.runtime import ensure_taichi  # noqa: E402

SYMMETRIC = {}
COMPRESSED = {"fluid.compressed_lattice": True}
RENORMALISED = {"numerics.pressure_gradient": "renormalised"}
VISCOUS = {"numerics.viscous_operator": "corrected"}
# the shipped symmetric / Lo & Shao operators are the defaults of the keys; each case file may choose others,
# so every row states all three keys explicitly
BASE = {"numerics.pressure_gradient": "symmetric", "numerics.viscous_operator": "lo_shao",
        "fluid.compressed_lattice": False}

TANKS = {  # name: overrides of cases/hydrostatic.toml (1 m x 0.5 m at dp = 20 mm as shipped)
    "1 m x 0.5 m, dp 20 mm": {},
    "0.8 m x 0.45 m, dp 20 mm": {"domain.upper": [0.8, 0.7], "fluid_blocks[0].upper": [0.8, 0.45]},
    "2 m x 0.25 m, dp 25 mm": {"domain.upper": [2.0, 0.5], "fluid_blocks[0].upper": [2.0, 0.25], "particles.spacing": 0.025},
    "0.4 m x 0.3 m, dp 10 mm": {"domain.upper": [0.4, 0.5], "fluid_blocks[0].upper": [0.4, 0.3], "particles.spacing": 0.01},
}
TANK_OPTIONS = {  # each option on its own, on the shipped tank: cases/studies/hydrostatic_operators.toml
    "symmetric": SYMMETRIC,
    "renormalised, compressed lattice": RENORMALISED | COMPRESSED,
    "renormalised, compressed lattice, no density diffusion": RENORMALISED | COMPRESSED | {"density_diffusion.model": "none"},
}
# mach_limit 0.2: the cases set c0 = 10 u_max exactly, so an accurate flow sits at the 0.1 guard at its peak
PLATES = {  # overrides of cases/poiseuille.toml (20 particles across, nu = 1e-6 m^2/s as shipped)
    "20 across, nu 1e-6": {},
    "40 across, nu 1e-6": {"particles.spacing": 2.5e-5},
    # twice the viscosity at the same c0: half the u_max, c0 = 20 u_max, the transient twice as fast
    "20 across, nu 2e-6": {"fluid.viscosity": 2e-6, "time.end": 0.5, "output.interval": 0.025},
    "20 across, wendland_c2": {"particles.kernel": "wendland_c2"},
}
FILMS = {  # overrides of cases/open_channel_laminar.toml (H = 10 mm, dp = 0.5 mm as shipped)
    "H 10 mm, dp 0.5 mm": {},
    "H 10 mm, dp 0.25 mm": {"particles.spacing": 0.00025, "time.end": 0.5},
    "H 6 mm, dp 0.5 mm": {"fluid_blocks[0].upper": [0.008, 0.006]},
}
VISCOUS_OPTIONS = {"lo_shao": {}, "corrected": VISCOUS}


def run(case: str, overrides: dict, out: Path):
    config = load(ROOT / "cases" / case, BASE | {"output.formats": ["hdf5"], "output.directory": str(out),
                                                  "numerics.mach_limit": 0.2} | overrides)
    out.mkdir(parents=True, exist_ok=True)
    sim, _ = assemble(config, out)
    sim.run()
    return config, out / "run.h5"


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--only", default="poiseuille,film,hydrostatic")
    parser.add_argument("--out", default="runs/operators")
    args = parser.parse_args()
    ensure_taichi("cpu", args.threads, "f64")
    only, out = args.only.split(","), Path(args.out)
    if "poiseuille" in only:
        table(out, "poiseuille.toml", ("plates", "viscous operator", "L2 error, last frame (%)",
                                       "centre velocity error (%)"), PLATES, VISCOUS_OPTIONS, _poiseuille)
    if "film" in only:
        table(out, "open_channel_laminar.toml", ("film", "viscous operator", "L2 error, largest after 0.4 s (%)",
                                                 "top-row velocity error (%)"), FILMS, VISCOUS_OPTIONS, _film)
    if "hydrostatic" in only:
        table(out, "hydrostatic.toml", ("tank", "pressure gradient", "largest pressure error (% rho0 g H)",
                                        "drift (dp/s)"), TANKS, TANK_OPTIONS, _tank, {"time.end": 5.0})


def table(out: Path, case: str, head: tuple, settings: dict, options: dict, measure, extra: dict | None = None):
    """One markdown table: a row per setting and option, its cells measure(config, run.h5)."""
    print("\n| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for setting, keys in settings.items():
        for option, option_keys in options.items():
            name = f"{setting}-{option}".replace(" ", "_").replace(",", "")
            config, h5 = run(case, keys | option_keys | (extra or {}), out / name)
            print(f"| {setting} | {option} | " + " | ".join(measure(config, h5)) + " |", flush=True)


def _poiseuille(config, h5):
    width = config.domain.upper[1] - config.domain.lower[1]
    m = validation.poiseuille(h5, config.gravity_vector()[0], config.fluid.viscosity, width)
    return f"{100 * m['l2_error_steady']:.2f}", f"{100 * m['centre_error']:+.2f}"


def _film(config, h5):
    m = validation.film(h5, nu=config.fluid.viscosity, settle_time=0.4)
    return f"{100 * m['l2_error_max']:.2f}", f"{100 * m['surface_error']:+.2f}"


def _tank(config, h5):
    m = validation.hydrostatic(h5, settle_time=4.0, drift_start=4.0)
    return f"{100 * m['pressure_error_max']:.2f}", f"{m['drift_in_dp_per_s']:.3f}"

if __name__ == "__main__":
    main()

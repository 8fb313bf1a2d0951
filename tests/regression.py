"""Short runs of the shipped cases whose results are stored in tests/data/regression/ and compared by
tests/test_regression.py: a change to the code's structure must leave them as they were.

    python tests/regression.py          # regenerate the stored results (only after a deliberate change of results)

Each entry: the case, its overrides, and what is kept. Poiseuille, the hydrostatic tank and 1 s of the
rough-bed channel keep the last frame's fluid state (compared to round-off); the dam break at dx = 0.04 m keeps
its surge front (largest x of the fluid, every frame) and its kinetic energy history (compared within 0.5%:
splashes amplify round-off once the surge hits the far wall).
"""
from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from helpers import CASES, frames, run_case  # noqa: E402

STORE = HERE / "data" / "regression"

# the operators the data was stored with (poiseuille.toml and hydrostatic.toml now ship corrected ones)
UNCORRECTED = {"numerics.pressure_gradient": "symmetric", "numerics.viscous_operator": "lo_shao",
               "fluid.compressed_lattice": False}
RUNS = {
    "poiseuille": ("poiseuille.toml", {"time.end": 0.2, "output.interval": 0.1} | UNCORRECTED),
    "hydrostatic": ("hydrostatic.toml", {"particles.spacing": 0.05, "time.end": 0.5, "output.interval": 0.25}
                    | UNCORRECTED),
    "channel": ("nichols.toml", {"time.end": 1.0, "output.interval": 0.5, "statistics.enabled": False}),
    # the sound speed and alpha the data was stored with (the case now ships 400 m/s and 0.005)
    "dam_break": ("dam_break.toml", {"particles.spacing": 0.04, "time.end": 1.0, "output.interval": 0.05,
                                     "fluid.sound_speed": 200.0, "viscosity.artificial_alpha": 0.01}),
}


def run(name: str, tmp: Path) -> dict[str, np.ndarray]:
    """Run entry ``name`` in ``tmp`` and return what is kept of it."""
    case, overrides = RUNS[name]
    _, h5 = run_case(CASES / case, tmp, overrides | {"output.formats": ["hdf5"]})
    stored = frames(h5)
    if name == "dam_break":
        import h5py

        with h5py.File(h5) as f:
            diag = {k: f["diagnostics"][k][...] for k in ("time", "kinetic_energy")}
        fronts = np.array([s["position"][s["kind"] == 0, 0].max() for _, s in stored])
        return {"frame_time": np.array([t for t, _ in stored]), "front": fronts,
                "time": diag["time"], "kinetic_energy": diag["kinetic_energy"]}
    t, last = stored[-1]
    fluid = last["kind"] == 0
    return {"time": np.array([t]), **{k: last[k][fluid] for k in ("position", "velocity", "density", "pressure")}}


def main() -> None:
    from taichi_sph.runtime import ensure_taichi

    ensure_taichi("cpu", None, "f64")
    STORE.mkdir(parents=True, exist_ok=True)
    for name in RUNS:
        with tempfile.TemporaryDirectory() as tmp:
            kept = run(name, Path(tmp))
        np.savez_compressed(STORE / f"{name}.npz", **kept)
        print(f"wrote {STORE / (name + '.npz')}")


if __name__ == "__main__":
    main()

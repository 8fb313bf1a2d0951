"""Running cases and reading run files in tests."""
from pathlib import Path

from taichi_sph.io.run_file import frames  # noqa: F401 (list of (time, dict of arrays) for every frame)

ROOT = Path(__file__).resolve().parents[1]
CASES = ROOT / "cases"
DATA = Path(__file__).resolve().parent / "data"


def kernel_sums(derived, state):
    """C_a = sum_b (m / rho_b) W_ab over every particle of ``state`` (fluid and wall), the particle itself
    included, with the Wendland C2 kernel of the case: brute force over all pairs, the tests' own check of the
    solver's sums (small tanks only)."""
    import numpy as np

    from taichi_sph.kernels import normalisation

    x, volume = state["position"], derived.mass / state["density"]
    q = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1) / derived.h
    t = np.clip(1.0 - 0.5 * q, 0.0, None)
    return (normalisation("wendland_c2", x.shape[1], derived.h) * t ** 4 * (2.0 * q + 1.0) * volume[None, :]).sum(axis=1)


def fluid(state):
    m = state["kind"] == 0
    return {k: v[m] for k, v in state.items()}


def run_case(case, tmp_path, overrides=None, diagnostics=()):
    """Run a case in-process with "section.key" overrides; returns (simulation summary, run.h5 path).
    ``diagnostics``: extra time-loop diagnostics (objects with after_step and results, see Simulation)."""
    from taichi_sph.assemble import assemble
    from taichi_sph.config import load

    overrides = dict(overrides or {})
    overrides.setdefault("output.directory", str(tmp_path / "run"))
    config = load(case, overrides)
    out = Path(config.output.directory)
    out.mkdir(parents=True, exist_ok=True)
    sim, _ = assemble(config, out)
    for d in diagnostics:
        sim.add_diagnostic(d)
    summary = sim.run()
    return summary, out / "run.h5"

"""Only the effects a scene calls for: a term that is off is never built, compiled or allocated."""
import numpy as np
import pytest

from helpers import CASES
from taichi_sph import passes as passes_module
from taichi_sph.assemble import build_solver
from taichi_sph.config import load


def small(case, **extra):
    overrides = {"particles.spacing": 0.05, "time.end": 0.01}
    overrides.update(extra)
    return load(CASES / case, overrides)


def _forbid(monkeypatch, module, name):
    def refuse(*args, **kwargs):
        raise AssertionError(f"{name} was built although the case switches it off")
    monkeypatch.setattr(module, name, refuse)


def test_switched_off_terms_are_never_built(monkeypatch):
    config = small("hydrostatic.toml", **{"viscosity.artificial_alpha": 0.0, "viscosity.laminar": False,
                                          "density_diffusion.model": "none", "numerics.pressure_gradient": "symmetric"})
    _forbid(monkeypatch, passes_module.viscosity, "make_artificial")
    _forbid(monkeypatch, passes_module.viscosity, "make_laminar")
    _forbid(monkeypatch, passes_module.density_diffusion, "make_density_diffusion")
    _, _, s = build_solver(config)
    s.compute_forces()
    s.step(1e-4)  # every kernel compiles here: none may reach a forbidden factory
    assert s.passes["forces"] == ["pressure", "gravity"]
    assert s.passes["density"] == ["continuity"]
    assert s.particles.wall_velocity is None and s.particles.wall_slip is None  # no viscosity: no wall velocity field
    assert not hasattr(s.pair_passes, "artificial_acceleration")
    assert "correction" not in s.passes and not hasattr(s.particles, "correction_scale")  # no kernel correction


@pytest.mark.parametrize("pressure, viscous, fields, forces", [
    ("symmetric", "corrected", {"correction_scale", "viscous_scale"}, ["pressure", "laminar_viscosity_corrected"]),
    ("renormalised", "lo_shao", {"correction_scale"}, ["pressure_renormalised"]),
    ("corrected", "lo_shao", {"correction_scale", "correction"}, ["pressure_corrected"]),
])
def test_corrected_operators_are_built_only_where_asked(pressure, viscous, fields, forces):
    """The correction pass and its fields exist only with a corrected operator, and only the fields it needs;
    the pressure term is replaced, not added to."""
    config = small("hydrostatic.toml", **{"numerics.pressure_gradient": pressure, "numerics.viscous_operator": viscous})
    _, _, s = build_solver(config)
    s.compute_forces()
    assert s.passes["correction"] == ["kernel_correction_matrix"]
    assert {f for f in ("correction_scale", "viscous_scale", "correction") if hasattr(s.particles, f)} == fields
    assert set(forces) <= set(s.passes["forces"])
    assert ("pressure" in s.passes["forces"]) == (pressure == "symmetric")


def test_enabled_terms_are_listed_and_change_the_result():
    base = small("hydrostatic.toml", **{"viscosity.artificial_alpha": 0.0, "density_diffusion.model": "none"})
    with_av = small("hydrostatic.toml", **{"viscosity.artificial_alpha": 0.5, "density_diffusion.model": "fourtakas"})
    results = []
    for cfg in (base, with_av):
        _, _, s = build_solver(cfg)
        rng = np.random.default_rng(0)
        state = s.state()
        v = state["velocity"]
        v[: s.n_fluid] = rng.normal(0, 0.1, (s.n_fluid, 2))
        s.load_state(state["position"], v, state["density"], state["acceleration"])
        s.compute_forces()
        results.append((s.passes, s.acceleration.to_numpy()[: s.n_fluid]))
    (p0, a0), (p1, a1) = results
    assert "artificial_viscosity" in p1["forces"] and "artificial_viscosity" not in p0["forces"]
    assert "density_diffusion_fourtakas" in p1["density"]
    assert np.abs(a1 - a0).max() > 1e-3


def test_passes_are_stored_in_the_output(tmp_path):
    import json

    import h5py

    from helpers import run_case
    _, h5 = run_case(CASES / "hydrostatic.toml", tmp_path, {"particles.spacing": 0.05, "time.end": 0.002,
                                                              "output.interval": 0.001})
    with h5py.File(h5) as f:
        passes = json.loads(f.attrs["passes"])
        derived = json.loads(f.attrs["derived"])
    assert passes["density"] == ["continuity", "density_diffusion_fourtakas"]
    for key in ("h", "c0", "B", "n_fluid", "n_wall", "initial_dt", "neighbours_mean"):
        assert key in derived
    assert derived["B"] == pytest.approx(derived["c0"] ** 2 * 1000.0 / 7.0)

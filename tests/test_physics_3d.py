"""The solver in three dimensions (domain.dimension = 3): the scene, and the analytic solutions of the 2D
validation (tests/test_physics.py) in 3D, on the shipped 3D cases and off their values."""
import numpy as np
import pytest

from helpers import CASES, fluid, frames, run_case
from taichi_sph.analysis import validation
from taichi_sph.analysis.references import poiseuille_series
from taichi_sph.config import load
from taichi_sph.parameters import derive
from taichi_sph.scenes import FREE_SLIP, NO_SLIP, build_scene

BOX = """
[domain]
dimension = 3
lower = [0.0, 0.0, 0.0]
upper = [0.4, 0.2, 0.3]
[walls]
x_min = "no_slip"
x_max = "no_slip"
y_min = "free_slip"
y_max = "free_slip"
z_min = "no_slip"
z_max = "no_slip"
[[fluid_blocks]]
lower = [0.0, 0.0, 0.0]
upper = [0.4, 0.2, 0.2]
[particles]
spacing = 0.02
lattice = "LATTICE"
[time]
end = 0.1
"""


@pytest.mark.parametrize("lattice", ["square", "hexagonal"])
def test_3d_scene_fills_the_block_and_walls_all_six_faces(lattice, tmp_path):
    """The fluid lattice fills its block (volume of the particles = the block's), and the wall layers close all six
    faces: every wall particle lies outside the domain, within the layers, and the side walls are free-slip."""
    case = tmp_path / "box.toml"
    case.write_text(BOX.replace("LATTICE", lattice))
    config = load(case)
    derived = derive(config)
    scene = build_scene(config, derived)
    x = scene.position
    inside = np.all((x >= 0.0) & (x <= np.array([0.4, 0.2, 0.3])), axis=1)
    f = scene.kind == 0
    assert np.all(inside[f]) and not np.any(inside[~f])
    assert scene.n_fluid * scene.mass / derived.rho0 == pytest.approx(0.4 * 0.2 * 0.2, rel=1e-9)
    assert np.all(x[f, 2] < 0.2) and x[f, 1].min() < 0.02 and x[f, 1].max() > 0.18  # the block's whole span
    layers = derived.wall_layers * 0.02
    walls = x[~f]
    assert walls.min(axis=0) == pytest.approx(-layers + 0.01) and walls.max(axis=0) == pytest.approx([0.4 + layers - 0.01, 0.2 + layers - 0.01, 0.3 + layers - 0.01])
    for k, lo, hi in ((0, 0.0, 0.4), (1, 0.0, 0.2), (2, 0.0, 0.3)):
        assert np.any(walls[:, k] < lo) and np.any(walls[:, k] > hi)  # both faces of every axis
    slip = scene.wall_slip[~f]
    only_side = ((walls[:, 1] < 0) | (walls[:, 1] > 0.2)) & np.all((walls[:, [0, 2]] > 0) & (walls[:, [0, 2]] < [0.4, 0.3]), axis=1)
    assert only_side.any() and np.all(slip[only_side] == FREE_SLIP)
    assert np.all(slip[(walls[:, 2] < 0) | (walls[:, 0] < 0)] == NO_SLIP)  # a corner with a no-slip wall is no-slip


COARSE_PLATES = {"particles.spacing": 1.0e-4, "domain.upper": [0.0008, 0.0008, 0.001],
                 "fluid_blocks[0].upper": [0.0008, 0.0008, 0.001]}
PLATES = {
    "10 across": COARSE_PLATES,
    "20 across (as shipped)": {},
    "nu 2e-6, wendland_c2": {"fluid.viscosity": 2e-6, "particles.kernel": "wendland_c2", "time.end": 0.5,
                             "output.interval": 0.025},
}


@pytest.mark.parametrize("plates", [pytest.param(v, id=k, marks=() if k == "10 across" else pytest.mark.slow)
                                    for k, v in PLATES.items()])
def test_poiseuille_3d_transient_and_steady_profile(plates, tmp_path):
    """Morris et al. (1997) between plates periodic in x and y (cases/poiseuille_3d.toml): the start-up within 2%
    (L2 / u_max) of the series solution at every frame and the centre velocity within 2% at the end; the flow stays
    along x and the same at every y. A 2D kernel normalisation, a wall or a periodic image missing along y changes
    the viscous force by far more than that."""
    _, h5 = run_case(CASES / "poiseuille_3d.toml", tmp_path, plates)
    nu = plates.get("fluid.viscosity", 1e-6)
    m = validation.poiseuille(h5, 1e-4, nu, 1e-3)
    assert m["l2_error_max"] < 0.02, m["errors"]
    assert abs(m["centre_error"]) < 0.02, m
    u_max = 1e-4 * 1e-3 ** 2 / (8 * nu)
    t, s = frames(h5)[-1]
    s = fluid(s)
    assert np.abs(s["velocity"][:, 1:]).max() < 0.01 * u_max
    span = s["position"][:, 1] < np.median(s["position"][:, 1])  # the two halves of the span
    ref = poiseuille_series(s["position"][:, 2], t, 1e-4, nu, 1e-3)
    halves = [np.mean(s["velocity"][h, 0]) / np.mean(ref[h]) for h in (span, ~span)]
    assert abs(halves[0] - halves[1]) < 0.005, halves


TANKS = {
    "0.5 m x 0.2 m, 0.3 m deep, dp 20 mm (as shipped)": {},
    "0.3 m x 0.3 m, 0.3 m deep, dp 25 mm": {"domain.upper": [0.3, 0.3, 0.4], "fluid_blocks[0].upper": [0.3, 0.3, 0.3],
                                           "particles.spacing": 0.025},
}


@pytest.mark.slow
@pytest.mark.parametrize("tank", TANKS.values(), ids=TANKS.keys())
def test_hydrostatic_pressure_and_drift_3d(tank, tmp_path):
    """Still water in a 3D tank (cases/hydrostatic_3d.toml): from 4 s to 5 s each particle's pressure against the
    weight of the water above it per unit bed area (validation.weight_above), binned in depth: within 2% of
    rho0 g H in every bin (issue 16), the interior gradient within 1.5% of rho0 g, and the largest particle drift
    over that second below the 0.1 dp/s issue 16 asks for (0.077 and 0.093 dp/s in these tanks, 99% of the
    particles under 0.05). The case runs without density diffusion; with it the particles beside the vertical
    edges where the end walls meet the side walls creep at 0.19-0.32 dp/s (docs/three_d.md). A leaking wall, a 2D
    kernel constant or an unsettled tank fails it by far more."""
    _, h5 = run_case(CASES / "hydrostatic_3d.toml", tmp_path, tank)
    m = validation.hydrostatic(h5, settle_time=4.0, drift_start=4.0)
    assert m["pressure_error_max"] < 0.02, m
    assert abs(m["gradient_ratio"] - 1.0) < 0.015, m
    assert m["drift_in_dp_per_s"] < 0.1, m


def test_3d_restart_continues_the_uninterrupted_run_and_units_are_totals(tmp_path):
    """A 3D run restarted from its frame continues the uninterrupted run to round-off, and its diagnostics are
    totals (J, kg), not per metre of width as in 2D."""
    import h5py

    from taichi_sph.cli import main

    case = tmp_path / "plates.toml"
    text = (CASES / "poiseuille_3d.toml").read_text()
    case.write_text(text.replace("spacing = 5.0e-5", "spacing = 1.0e-4").replace("upper = [0.0008, 0.0004, 0.001]",
                                                                                  "upper = [0.0008, 0.0008, 0.001]"))
    full, part = tmp_path / "full", tmp_path / "part"
    assert main([str(case), "--out", str(full), "--t-end", "0.1", "--quiet"]) == 0
    assert main([str(case), "--out", str(part), "--t-end", "0.05", "--quiet"]) == 0
    assert main([str(case), "--restart", str(part / "run.h5"), "--t-end", "0.1", "--quiet"]) == 0
    a, b = frames(full / "run.h5"), frames(part / "run.h5")
    assert a[-1][1]["position"].shape[1] == 3 and [t for t, _ in a] == pytest.approx([t for t, _ in b])
    for key in ("position", "velocity", "density"):
        np.testing.assert_allclose(b[-1][1][key], a[-1][1][key], rtol=1e-12, atol=1e-18)
    with h5py.File(full / "run.h5") as f:
        assert f["diagnostics/kinetic_energy"].attrs["units"] == "J"
        assert f.attrs["dimension"] == 3


def test_side_wall_drag_is_the_bed_drag_across_each_wall_zone():
    """bed_drag.side_walls (3D): beside each side wall, within the zone's thickness, the bed's drag law
    -Cd u|u| / (2 ds) with the bed's zone edge; nothing in the middle of the span; its numpy twin agrees."""
    import taichi as ti

    from taichi_sph.physics.bed_drag import make_side_wall_drag, side_wall_fraction

    cd, rd, ds, dp = 0.5, 0.012, 0.024, 0.002
    faces = ((0.0, 1), (0.05, -1))
    drag = make_side_wall_drag(cd, rd, ds, dp, faces, False)

    @ti.kernel
    def probe(y: ti.f64) -> ti.types.vector(3, ti.f64):
        return drag(ti.Vector([0.2, 0.0, 0.05]), y)

    u = np.array([0.2, 0.0, 0.05])
    full = -cd / (2 * ds) * np.linalg.norm(u) * u
    for y, share in ((0.003, 1.0), (0.047, 1.0), (rd, 0.5), (0.05 - rd, 0.5), (0.025, 0.0)):
        np.testing.assert_allclose(probe(y), share * full, rtol=1e-12, atol=1e-15)
        assert side_wall_fraction(y, rd, dp, faces) == pytest.approx(share, abs=1e-12)


SIDE_WALLS_2D = """
[domain]
lower = [0.0, 0.0]
upper = [0.1, 0.1]
[walls]
z_min = "no_slip"
[[fluid_blocks]]
lower = [0.0, 0.0]
upper = [0.1, 0.05]
[particles]
spacing = 0.005
[bed_drag]
enabled = true
side_walls = true
[time]
end = 0.1
"""


@pytest.mark.parametrize("text, message", [
    (SIDE_WALLS_2D, "is for 3D cases"),
    (BOX.replace("LATTICE", "square").replace("[time]", "[bed_drag]\nside_walls = true\n[time]"), "needs bed_drag.enabled"),
    (BOX.replace("LATTICE", "square") + "[[obstacles]]\nlower = [0.1, 0.0, 0.0]\nupper = [0.2, 0.2, 0.05]\n", "2D only"),
    (BOX.replace("LATTICE", "square").replace("[time]", "[inflow]\nenabled = true\ndischarge = 0.01\ndepth = 0.05\n[time]"), "2D only"),
    (BOX.replace("LATTICE", "square").replace('y_min = "free_slip"\ny_max = "free_slip"\n', "")
     .replace("[time]", "[bed_drag]\nenabled = true\nside_walls = true\n[time]"), "needs a side wall"),
])
def test_3d_refuses_what_it_cannot_build(text, message, tmp_path):
    from taichi_sph.config import ConfigError

    case = tmp_path / "case.toml"
    case.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load(case)


# cases/nichols.toml extruded 50 mm (H) along y and periodic in y, as benchmarks/channel_3d.py's extrude writes it
CHANNEL_3D = {"domain.dimension": 3, "domain.lower": [0.0, 0.0, 0.0], "domain.upper": [0.1, 0.05, 0.1],
              "domain.periodic": ["x", "y"], "fluid_blocks[0].lower": [0.0, 0.0, 0.0],
              "fluid_blocks[0].upper": [0.1, 0.05, 0.05]}


def _lowest_fluid(h5) -> float:
    return min(float(fluid(s)["position"][:, -1].min()) for _, s in frames(h5))


@pytest.mark.slow
def test_3d_mixing_length_channel_keeps_its_near_bed_layer_with_bed_repulsion(tmp_path):
    """The rough-bed channel (cases/nichols.toml) at dp = 5 mm, extruded 50 mm along y and periodic in y: with the
    hydrostatic split alone its near-bed fluid sinks half a spacing into the bed by 3.4 s (docs/three_d.md); with
    fluid.bed_repulsion it stays within dp/10 of the face to 5 s, and spins up as the 2D run with the same
    settings does (bulk velocity within 3% at 5 s; the 2D run is a separate solver, not the 3D one's formula)."""
    import h5py

    common = {"particles.spacing": 0.005, "fluid.bed_repulsion": True, "time.end": 5.0, "statistics.enabled": False}
    bulk = {}
    for name, extra in (("2d", {}), ("3d", CHANNEL_3D)):
        _, h5 = run_case(CASES / "nichols.toml", tmp_path / name, common | extra)
        with h5py.File(h5, "r") as f:
            bulk[name] = float(f["diagnostics/bulk_velocity"][-1])
        assert _lowest_fluid(h5) > -0.1 * 0.005, name
    assert bulk["3d"] / bulk["2d"] == pytest.approx(1.0, abs=0.03), bulk


@pytest.mark.slow
def test_3d_mixing_length_channel_reproduces_the_2d_force_balance_and_profile(tmp_path):
    """Issue 16's channel check: the rough-bed channel (cases/nichols.toml) at dp = 5 mm, extruded 50 mm along y
    and periodic in y, with the mixing length, bed_repulsion, the kernel-sum density relaxation and Fickian
    shifting that keeps the velocity, in 2D and in 3D, each to the end of its statistics (10 s of averaging
    after the steady test): the 3D force balance within 5% of the 2D one, and the 3D mean profile within
    0.1 u* rms of the 2D one above the roughness zone (benchmarks/channel_3d.py --shifting, docs/three_d.md:
    0.067 u* rms, 1.001 / 1.002). Without the relaxation and shifting the same pair differs by 0.31 u* rms,
    because the pressure's pairs carry a different spurious stress in 2D and 3D, so the check can fail; and
    the two are separate solvers (2D and 3D kernels, neighbour grids and walls)."""
    import sys

    sys.path.insert(0, str(CASES.parent / "benchmarks"))
    from channel_3d import compare

    common = {"particles.spacing": 0.005, "fluid.bed_repulsion": True, "statistics.averaging_time": 10.0,
              "numerics.density_relaxation": "kernel_sum", "numerics.shifting": "fickian",
              "numerics.shifting_velocity": "kept"}
    runs = {}
    for name, extra in (("2d", {}), ("3d", CHANNEL_3D)):
        _, h5 = run_case(CASES / "nichols.toml", tmp_path / name, common | extra)
        runs[name] = h5.parent
    result = compare(runs["2d"], runs["3d"])
    assert result["force_balance_ratio"] == pytest.approx(1.0, abs=0.05), result
    assert result["profile_rms_difference_u_star"] < 0.1, result

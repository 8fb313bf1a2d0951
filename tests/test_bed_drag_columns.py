"""bed_drag.area = "column" (taichi_sph/physics/bed_drag.py, passes.py): the drag per unit bed area of a full zone.

What each check tests:
- built only when asked: without the key no column field exists and the pass list says bed_drag; refused
  without the drag and over a bed that is not flat;
- the columns' water volumes and scales are those of the formula, computed here in numpy from the particles
  (a wrong weight, a wrong wrap at the periodic seam or a drag that skips the scale fails);
- the point of it: with a third of the zone's water lifted out of it, the drag per particle falls with the
  particles the zone lost, while the drag per column stays that of the zone filled with water (to the zone's
  mean density), and an emptied column is scaled by at most MAX_COLUMN_SCALE.
"""
import numpy as np
import pytest
import taichi as ti

from helpers import CASES
from taichi_sph.assemble import build_solver
from taichi_sph.config import ConfigError, load
from taichi_sph.physics.bed_drag import MAX_COLUMN_SCALE, drag_factor, zone_fraction

LENGTH = 0.072  # three columns of the 24 mm spheres
SPEED = 0.3


def channel(area="column", dimension=2, **extra):
    """The reference channel in a 72 mm periodic reach (3D: 24 mm wide, dp 4 mm), every particle at SPEED."""
    if dimension == 2:
        overrides = {"domain.upper": [LENGTH, 0.1], "fluid_blocks[0].upper": [LENGTH, 0.05]}
    else:
        overrides = {"domain.dimension": 3, "domain.lower": [0.0, 0.0, 0.0], "domain.upper": [LENGTH, 0.048, 0.1],
                     "domain.periodic": ["x", "y"], "fluid_blocks[0].lower": [0.0, 0.0, 0.0],
                     "fluid_blocks[0].upper": [LENGTH, 0.048, 0.05], "particles.spacing": 0.004,
                     "fluid.hydrostatic_split": False}
    config = load(CASES / "nichols.toml", overrides | {"time.end": 0.01, "statistics.enabled": False,
                                                      "fluid.initial_profile": "uniform", "bed_drag.area": area} | extra)
    derived, _, s = build_solver(config)
    return config, derived, s


def drag_on(s, position):
    """Load the fluid at ``position`` (every particle at SPEED along x), run the force pass, and return each
    fluid particle's bed-drag acceleration along x (flat_bed_drag, as the force pass and the statistics use it)."""
    state = s.state()
    n = s.n_fluid
    full = state["position"].copy()
    full[:n] = position
    velocity = np.zeros_like(full)
    velocity[:n, 0] = SPEED
    s.load_state(full, velocity, state["density"], np.zeros_like(full))
    s.compute_forces()
    out = ti.field(ti.f64, n)
    passes = s.pair_passes

    @ti.kernel
    def read():
        for i in range(n):
            out[i] = passes.flat_bed_drag(i)[0]

    read()
    return out.to_numpy()


def numpy_scales(config, derived, position, density):
    """The columns' scales Rd w / sum f V from the formula (bed_drag.py's module doc), in numpy, and each
    particle's scale, linear between the column centres (bilinear in 3D); columns along x (and y) of a
    periodic box."""
    d = config.bed_drag
    extent = np.asarray(config.domain.upper[:-1]) - np.asarray(config.domain.lower[:-1])
    counts = np.maximum(1, np.round(extent / d.sphere_diameter).astype(int))
    widths = extent / counts
    volume = zone_fraction(position[:, -1], d.zone_thickness, derived.dp) * derived.mass / density
    t = position[:, :-1] / widths - 0.5
    low = np.floor(t).astype(int)
    frac = t - low
    corners = []  # (flat column index, weight) of each corner
    for corner in np.ndindex(*(2,) * len(counts)):
        index, weight = np.zeros(len(position), dtype=int), np.ones(len(position))
        stride = 1
        for k, up in enumerate(corner):
            index += ((low[:, k] + up) % counts[k]) * stride
            weight *= frac[:, k] if up else 1.0 - frac[:, k]
            stride *= counts[k]
        corners.append((index, weight))
    sums = np.zeros(int(np.prod(counts)))
    for index, weight in corners:
        np.add.at(sums, index, weight * volume)
    scales = np.minimum(d.zone_thickness * np.prod(widths) / sums, MAX_COLUMN_SCALE)
    return scales, sum(weight * scales[index] for index, weight in corners)


def test_drag_per_column_is_built_only_when_asked():
    _, _, off = channel("particle")
    assert "bed_drag" in off.passes["forces"] and not hasattr(off.pair_passes, "drag_scale")
    _, _, on = channel()
    assert "bed_drag (per bed column)" in on.passes["forces"] and on.pair_passes.drag_column_counts == (3,)
    with pytest.raises(ConfigError, match="bed_drag.area.*bed_drag.enabled"):
        load(CASES / "nichols.toml", {"bed_drag.enabled": False, "bed_drag.area": "column"})
    with pytest.raises(ConfigError, match="bed_drag.area.*flat bed"):
        load(CASES / "nichols.toml", {"bed_drag.area": "column", "statistics.enabled": False, "fluid.initial_profile": "uniform",
                                      "bed.profile": [[0.0, 0.0], [0.05, 0.002], [0.1, 0.0]]})


def test_column_scales_are_the_formulas_and_scale_the_drag():
    config, derived, s = channel()
    n = s.n_fluid
    state = s.state()
    position = state["position"][:n].copy()
    position[:, 0] = (position[:, 0] + 0.3 * derived.dp) % LENGTH  # off the lattice's symmetry, across the seam
    a = drag_on(s, position)
    density = s.state()["density"][:n]
    scales, particle_scale = numpy_scales(config, derived, position, density)
    np.testing.assert_allclose(s.pair_passes.drag_scale.to_numpy(), scales, rtol=1e-12)
    factor = drag_factor(config.bed_drag.drag_coefficient, config.bed_drag.sphere_diameter, derived.dp)
    expected = -factor * zone_fraction(position[:, -1], config.bed_drag.zone_thickness, derived.dp) * SPEED ** 2
    np.testing.assert_allclose(a, expected * particle_scale, rtol=1e-10, atol=1e-14)


def test_a_thinned_zone_keeps_the_drag_of_a_full_one():
    config, derived, column = channel()
    _, _, particle = channel("particle")
    n = column.n_fluid
    start = column.state()["position"][:n].copy()
    zone = config.bed_drag.zone_thickness
    inside = np.flatnonzero(start[:, -1] < zone)
    thinned = start.copy()
    thinned[inside[::3], -1] += 0.056  # a third of the zone's particles lifted out of it, above the water
    mass = derived.mass
    full_zone = -drag_factor(config.bed_drag.drag_coefficient, config.bed_drag.sphere_diameter, derived.dp) \
        * SPEED ** 2 * config.fluid.density * zone * LENGTH  # the drag force of the zone filled with water at rho0
    per_particle = [mass * drag_on(particle, p).sum() for p in (start, thinned)]
    per_column = [mass * drag_on(column, p).sum() for p in (start, thinned)]
    assert per_particle[1] / per_particle[0] == pytest.approx(2.0 / 3.0, abs=0.03)
    for force in per_column:  # the zone's water is compressed by at most g H / c0^2 = 1.4% (c0 = 6 m/s)
        assert force / full_zone == pytest.approx(1.0, abs=0.015)
    assert per_column[1] / per_column[0] == pytest.approx(1.0, abs=0.005)
    emptied = start.copy()
    emptied[inside[np.arange(len(inside)) % 5 != 0], -1] += 0.056  # four fifths lifted out
    drag_on(column, emptied)
    np.testing.assert_allclose(column.pair_passes.drag_scale.to_numpy(), MAX_COLUMN_SCALE)


def test_drag_per_column_in_3d_tiles_x_and_y():
    config, derived, s = channel(dimension=3)
    assert s.pair_passes.drag_column_counts == (3, 2)
    n = s.n_fluid
    position = s.state()["position"][:n].copy()
    position[:, 0] = (position[:, 0] + 0.3 * derived.dp) % LENGTH
    position[:, 1] = (position[:, 1] + 0.6 * derived.dp) % 0.048
    a = drag_on(s, position)
    scales, particle_scale = numpy_scales(config, derived, position, s.state()["density"][:n])
    np.testing.assert_allclose(s.pair_passes.drag_scale.to_numpy(), scales, rtol=1e-12)
    factor = drag_factor(config.bed_drag.drag_coefficient, config.bed_drag.sphere_diameter, derived.dp)
    expected = -factor * zone_fraction(position[:, -1], config.bed_drag.zone_thickness, derived.dp) * SPEED ** 2
    np.testing.assert_allclose(a, expected * particle_scale, rtol=1e-10, atol=1e-14)

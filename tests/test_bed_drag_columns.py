"""bed_drag.area = "column" and "layer" (taichi_sph/physics/bed_drag.py, passes.py): the drag of a full zone, per unit
bed area (column) and at each height (layer).

What each check tests:
- built only when asked: without the key no column field exists and the pass list says bed_drag; refused
  without the drag and over a bed that is not flat;
- the columns' water volumes and scales are those of the formula, computed here in numpy from the particles
  (a wrong weight, a wrong wrap at the periodic seam or a drag that skips the scale fails);
- the point of it: with a third of the zone's water lifted out of it, the drag per particle falls with the
  particles the zone lost, while the drag per column stays that of the zone filled with water (to the zone's
  mean density), and an emptied column is scaled by at most MAX_COLUMN_SCALE;
- area = layer: the column layers' scales are those of the formula (hats dp apart, in numpy here), and its point:
  with the zone's rows crowded towards its top or lifted off the bed under a sheared u(z), the drag stays within
  4% of the filled zone's rho0 D int f u^2 dz, where the drag per particle and per column are off by 25-32%.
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


def drag_on(s, position, speed=SPEED):
    """Load the fluid at ``position`` (every particle at ``speed`` along x, a number or one per particle), run the
    force pass, and return each fluid particle's bed-drag acceleration along x (flat_bed_drag, as the force pass
    and the statistics use it)."""
    state = s.state()
    n = s.n_fluid
    full = state["position"].copy()
    full[:n] = position
    velocity = np.zeros_like(full)
    velocity[:n, 0] = speed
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


def column_corners(config, position):
    """The bed columns (about ds wide, along x and y of a periodic box) of each particle: (counts, widths, and
    (flat column index, weight) of each of its 2 (3D: 4) corners, linear between the column centres)."""
    d = config.bed_drag
    extent = np.asarray(config.domain.upper[:-1]) - np.asarray(config.domain.lower[:-1])
    counts = np.maximum(1, np.round(extent / d.sphere_diameter).astype(int))
    widths = extent / counts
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
    return counts, widths, corners


def numpy_scales(config, derived, position, density):
    """The columns' scales Rd w / sum f V from the formula (bed_drag.py's module doc), in numpy, and each
    particle's scale, linear between the column centres (bilinear in 3D)."""
    d = config.bed_drag
    counts, widths, corners = column_corners(config, position)
    volume = zone_fraction(position[:, -1], d.zone_thickness, derived.dp) * derived.mass / density
    sums = np.zeros(int(np.prod(counts)))
    for index, weight in corners:
        np.add.at(sums, index, weight * volume)
    scales = np.minimum(d.zone_thickness * np.prod(widths) / sums, MAX_COLUMN_SCALE)
    return scales, sum(weight * scales[index] for index, weight in corners)


@pytest.mark.parametrize("area", ["column", "layer"])
def test_drag_per_column_or_layer_is_refused_without_the_drag_or_over_a_bed_that_is_not_flat(area):
    with pytest.raises(ConfigError, match="bed_drag.area.*bed_drag.enabled"):
        load(CASES / "nichols.toml", {"bed_drag.enabled": False, "bed_drag.area": area})
    with pytest.raises(ConfigError, match="bed_drag.area.*flat bed"):
        load(CASES / "nichols.toml", {"bed_drag.area": area, "statistics.enabled": False, "fluid.initial_profile": "uniform",
                                      "bed.profile": [[0.0, 0.0], [0.05, 0.002], [0.1, 0.0]]})


def test_drag_per_column_is_built_only_when_asked():
    _, _, off = channel("particle")
    assert "bed_drag" in off.passes["forces"] and not hasattr(off.pair_passes, "drag_scale")
    _, _, on = channel()
    assert "bed_drag (per bed column)" in on.passes["forces"] and on.pair_passes.drag_column_counts == (3,)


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


def hats(z, dp, count):
    """(count, n) hat weights of heights z on the layer nodes (k + 1/2) dp, written out here: the lowest node takes
    all below it, the top node's upper half goes to no node."""
    weights = np.zeros((count, len(z)))
    for k in range(count):
        node = (k + 0.5) * dp
        w = np.clip(1.0 - np.abs(z - node) / dp, 0.0, None)
        if k == 0:
            w = np.where(z < node, 1.0, w)
        weights[k] = w
    return weights


def test_layer_scales_are_the_formulas_and_scale_the_drag():
    config, derived, s = channel("layer")
    dp, zone = derived.dp, config.bed_drag.zone_thickness
    assert "bed_drag (per bed column and layer)" in s.passes["forces"]
    count = s.pair_passes.drag_layer_count
    assert count == 7 and (count - 0.5) * dp >= zone + 0.5 * dp  # the top node at or above the zone's edge
    n = s.n_fluid
    rng = np.random.default_rng(3)
    position = s.state()["position"][:n].copy()
    position[:, 0] = (position[:, 0] + 0.3 * dp) % LENGTH
    position[:, 1] += rng.uniform(-0.3, 0.3, n) * dp  # rows off the nodes, some particles below the lowest
    a = drag_on(s, position)
    counts, widths, corners = column_corners(config, position)
    phi = hats(position[:, -1], dp, count)
    sums = np.zeros((int(np.prod(counts)), count))
    for index, weight in corners:
        for k in range(count):
            np.add.at(sums[:, k], index, weight * phi[k] * derived.mass / config.fluid.density)
    scales = np.minimum(dp * np.prod(widths) / sums, MAX_COLUMN_SCALE)
    np.testing.assert_allclose(s.pair_passes.drag_scale.to_numpy(), scales.ravel(), rtol=1e-12)
    particle_scale = sum(weight * (phi * scales[index].T).sum(axis=0) for index, weight in corners)
    factor = drag_factor(config.bed_drag.drag_coefficient, config.bed_drag.sphere_diameter, dp)
    expected = -factor * zone_fraction(position[:, -1], zone, dp) * SPEED ** 2 * particle_scale
    np.testing.assert_allclose(a, expected, rtol=1e-10, atol=1e-14)


def test_drag_per_layer_is_the_filled_zones_however_the_particles_fill_it():
    solvers = {area: channel(area) for area in ("particle", "column", "layer")}
    config, derived, s = solvers["layer"]
    dp, zone = derived.dp, config.bed_drag.zone_thickness
    start = s.state()["position"][:s.n_fluid].copy()
    crowded, lifted = start.copy(), start.copy()
    inside = start[:, -1] < zone
    crowded[inside, -1] = 0.004 + 0.7 * (start[inside, -1] - 0.001)  # the zone's rows squeezed into 4-12 mm
    lifted[:, -1] += 0.35 * dp  # every row lifted off the bed
    grid = np.linspace(0.0, zone + dp, 200001)
    for speed in (lambda z: SPEED * z / 0.05, lambda z: SPEED * np.sqrt(z / 0.05)):  # sheared: the top weighs most
        integrand = zone_fraction(grid, zone, dp) * speed(grid) ** 2
        full_zone = -drag_factor(config.bed_drag.drag_coefficient, config.bed_drag.sphere_diameter, dp) \
            * config.fluid.density * LENGTH * float(np.sum(0.5 * (integrand[1:] + integrand[:-1]) * np.diff(grid)))
        for arrangement in (start, crowded, lifted):
            force = {area: derived.mass * drag_on(solver, arrangement, speed(arrangement[:, -1])).sum() / full_zone
                     for area, (_, _, solver) in solvers.items()}
            assert force["layer"] == pytest.approx(1.0, abs=0.04)
            if arrangement is crowded:  # the drag per particle or per column weights the crowded top
                assert force["particle"] > 1.2 and force["column"] > 1.2

"""The 3D dam-break slab (cases/dam_break_3d.toml, benchmarks/dam_break_3d.py) against its 2D cross-section.

What it tests: between free-slip side walls the slab is the 2D dam break repeated along y, so its surge front
must follow the 2D run at the same dx, h, c0 and viscosities. A 3D kernel, wall or neighbour search that got a
factor wrong (a normalisation, a missing layer of neighbours along y, a side wall that pushes or holds the water)
would change the collapse and the front's speed. The fast tests check that the case is the 2D case's cross-section
extruded, that each y layer of the 3D start is the 2D start, and that a short coarse run collapses as the 2D one
does; the slow test runs the shipped case and its cross-section to the far-wall impact and asserts the 3% of
issue 16 at every frame.
"""
import dataclasses
import sys

import numpy as np
import pytest

from helpers import CASES, ROOT, frames, run_case
from taichi_sph.config import load
from taichi_sph.parameters import derive
from taichi_sph.scenes import FLUID, FREE_SLIP, NO_SLIP, WALL, build_scene

sys.path.insert(0, str(ROOT / "benchmarks"))
from dam_break_3d import CASE, TOLERANCE, compare_fronts, cross_section  # noqa: E402

# the keys in which the 3D case's cross-section may differ from cases/dam_break.toml (each is justified in the
# case file): the spacing, the sound speed and alpha (alpha c0 kept), the lowered lid, the end and the frames
CHOSEN = {("particles", "spacing"), ("fluid", "sound_speed"), ("viscosity", "artificial_alpha"),
          ("domain", "upper"), ("time", "end"), ("output", "interval"), ("output", "formats"),
          ("output", "directory"), ("case", "name"), ("case", "description")}


def _differences(a, b) -> set:
    out = set()
    for section in dataclasses.fields(a):
        x, y = getattr(a, section.name), getattr(b, section.name)
        if dataclasses.is_dataclass(x):
            out |= {(section.name, f.name) for f in dataclasses.fields(x) if getattr(x, f.name) != getattr(y, f.name)}
        elif section.name not in ("source", "toml_text") and x != y:
            out.add((section.name, ""))
    return out


def test_case_is_the_2d_case_extruded_between_free_slip_walls():
    slab = load(CASE)
    dp = slab.particles.spacing
    assert slab.dim == 3 and (slab.walls.y_min, slab.walls.y_max) == ("free_slip", "free_slip")
    span = slab.domain.upper[1] - slab.domain.lower[1]
    assert 4 <= round(span / dp) <= 6
    assert slab.fluid_blocks[0].lower[1] == slab.domain.lower[1] and slab.fluid_blocks[0].upper[1] == slab.domain.upper[1]
    section, plain = load(CASE, cross_section(slab)), load(CASES / "dam_break.toml")
    assert _differences(section, plain) <= CHOSEN, _differences(section, plain) - CHOSEN
    assert section.fluid_blocks == plain.fluid_blocks and section.domain.lower == plain.domain.lower
    assert section.domain.upper[0] == plain.domain.upper[0]
    # the lid lowered, but not into the column's kernel support
    assert section.domain.upper[1] - section.fluid_blocks[0].upper[1] >= 2 * slab.particles.h_over_dp * dp
    assert section.viscosity.artificial_alpha * section.fluid.sound_speed == pytest.approx(
        plain.viscosity.artificial_alpha * plain.fluid.sound_speed)


def test_each_layer_of_the_start_is_the_cross_section():
    slab = load(CASE)
    section = load(CASE, cross_section(slab))
    s3, s2 = build_scene(slab, derive(slab)), build_scene(section, derive(section))
    fluid3, fluid2 = s3.position[s3.kind == FLUID], s2.position[s2.kind == FLUID]
    layers = np.unique(fluid3[:, 1].round(9))
    assert len(layers) == round((slab.domain.upper[1] - slab.domain.lower[1]) / slab.particles.spacing)
    dy = layers[1] - layers[0]
    for y in layers:
        layer = np.abs(fluid3[:, 1] - y) < 1e-9
        assert np.allclose(np.sort(fluid3[layer][:, [0, 2]], axis=0), np.sort(fluid2, axis=0), rtol=0, atol=1e-12)
        assert np.allclose(np.sort(s3.density[s3.kind == FLUID][layer]), np.sort(s2.density[s2.kind == FLUID]))
    assert s3.mass == pytest.approx(s2.mass * dy, rel=1e-12)  # 2D mass is per metre of width
    # the side walls are free-slip but where they meet a no-slip wall (the bed, the ends, the lid)
    walls = s3.kind == WALL
    y = s3.position[:, 1]
    side = walls & ((y < slab.domain.lower[1]) | (y > slab.domain.upper[1]))
    x, z = s3.position[:, 0], s3.position[:, 2]
    inner = side & (x > 0) & (x < slab.domain.upper[0]) & (z > 0) & (z < slab.domain.upper[2])
    assert inner.any() and np.all(s3.wall_slip[inner] == FREE_SLIP)
    assert np.all(s3.wall_slip[side & ~inner] == NO_SLIP)


SHORT = {"particles.spacing": 0.1, "domain.upper": [4.0, 0.4, 2.2], "fluid_blocks[0].upper": [1.0, 0.4, 2.0],
         "time.end": 0.06, "output.interval": 0.03}


def test_short_coarse_slab_collapses_as_its_cross_section(tmp_path):
    """dx = 0.1 m, 4 layers, 0.06 s: the column's mean velocity (x and z) follows the 2D run within 3%, the slab
    stays between its side walls and mirror-symmetric about its mid-plane, and its mean spanwise velocity is nil."""
    slab = load(CASE, SHORT)
    summary3, h5_3d = run_case(CASE, tmp_path / "3d", SHORT)
    summary2, h5_2d = run_case(CASE, tmp_path / "2d", SHORT | cross_section(slab))
    assert summary3.end_time == pytest.approx(0.06) and summary2.end_time == pytest.approx(0.06)
    (t3, s3), (t2, s2) = frames(h5_3d)[-1], frames(h5_2d)[-1]
    f3, f2 = s3["kind"] == FLUID, s2["kind"] == FLUID
    v3, v2 = s3["velocity"][f3], s2["velocity"][f2]
    assert v2[:, 1].mean() < -0.2  # it is falling (g t = 0.59 m/s at t = 0.06 s; the column's mean lags it)
    assert v3[:, 0].mean() == pytest.approx(v2[:, 0].mean(), rel=0.03)
    assert v3[:, 2].mean() == pytest.approx(v2[:, 1].mean(), rel=0.03)
    assert abs(v3[:, 1].mean()) < 1e-6 * np.abs(v3).max()
    y = s3["position"][f3, 1]
    assert y.min() > slab.domain.lower[1] and y.max() < slab.domain.upper[1]
    # the mirror image of the slab about y = 0.2 m is the slab, with v_y reversed
    mirror = s3["position"][f3] * [1, -1, 1] + [0, 0.4, 0]
    order_a, order_b = np.lexsort(s3["position"][f3].round(6).T), np.lexsort(mirror.round(6).T)
    assert np.allclose(s3["position"][f3][order_a], mirror[order_b], atol=1e-8)
    assert np.allclose(v3[order_a], (v3 * [1, -1, 1])[order_b], atol=1e-8)


@pytest.mark.slow
def test_slab_front_within_3_percent_of_the_cross_section_to_the_impact(tmp_path):
    """The shipped case (dx = 0.04 m, 5 layers, c0 = 200 m/s) and its cross-section to t = 0.75 s: at every frame
    up to the far-wall impact the 3D front within 3% of the 2D one; both reach the wall by the end."""
    slab = load(CASE)
    _, h5_3d = run_case(CASE, tmp_path / "3d", {"output.formats": ["hdf5"]})
    _, h5_2d = run_case(CASE, tmp_path / "2d", cross_section(slab))
    m = compare_fronts(h5_3d, h5_2d, slab.domain.upper[0], slab.particles.spacing)
    assert m["impact_time"] == pytest.approx(0.7, abs=0.03)  # the 2D front at the wall (0.69 s at dx = 0.01 m)
    assert len(m["time"]) >= 30
    assert np.abs(m["relative"]).max() < TOLERANCE, dict(zip(m["time"], m["relative"]))
    assert m["front_3d"][-1] > slab.domain.upper[0] - slab.particles.spacing

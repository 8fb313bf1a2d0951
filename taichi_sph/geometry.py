"""Bed geometry: wall particles for a bed profile (``bed.profile``, a polyline) and for solid boxes
(``[[obstacles]]``), the fluid they displace, and the local bed height z_b(x) of the drag and the mixing length.

Pure numpy. scenes.build_scene calls ``outside_solids`` and ``solid_walls``, assemble.physics_spec ``local_bed``,
and the guardrails ``penetration`` (guards.py). The layout (docs/geometry.md):

- **Bed profile.** In each column of the domain's x lattice, x_i = x_min + (i + 1/2) dp (the columns of the z_min
  wall), wall particles at z_b(x_i) - (k + 1/2) dp for k = 0 .. wall_layers - 1, and further down while a particle
  lies within wall_layers dp of the profile (under a slope steeper than about 0.6, and under a steep rise). On a
  flat profile at the domain's floor these are the z_min layers exactly; on a slope the columns shear the lattice,
  which keeps one particle per dp^2, as the flat walls have. They replace the walls.z_min layers
  inside the domain's x range (the corner particles under the side walls, and the bed under open boundaries'
  buffers, stay) and take walls.z_min's condition.
- **Box.** Clipped to the domain, on a lattice of about dp (n = round(size / dp) rows per axis, spacing size / n,
  half a spacing inside each face), only the wall_layers rows next to its faces: the kernel sees no deeper. Its
  particles below the profile (the bed's layers are there) or inside an earlier box are dropped.
- **Fluid.** The fluid blocks' lattice is cut at the solids' surfaces: a lattice point below the profile or inside
  (or on) a box is removed, one outside stays, however near. Each point stands for its lattice cell, so the fluid
  next to a slope is on average half a row from it, as next to a flat wall; a fluid particle starts at least
  about dp/2 from a wall particle (the first layer is dp/2 behind the surface). A clearance leaves a gap that the bed does not carry: still water 0.4 m deep over a
  0.2 slope (dp = 0.02 m) starts with a mean vertical acceleration of -4.1 m/s^2 with a clearance of 0.4 dp,
  -1.7 m/s^2 with 0.2 dp, +0.5 m/s^2 without (a flat tank: -0.1 m/s^2; benchmarks/still_water_geometry.py).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import Config, ConfigError
from .physics.spec import LocalBed

NO_SLIP, FREE_SLIP = 0, 1  # physics/walls.wall_velocity's slip flag (as scenes.NO_SLIP, FREE_SLIP)
SLIP = {"no_slip": NO_SLIP, "free_slip": FREE_SLIP}


@dataclass(frozen=True)
class Box:
    lower: np.ndarray
    upper: np.ndarray
    slip: int


@dataclass(frozen=True)
class Solids:
    """The case's solids: the bed profile's vertices (None without one) and the boxes, clipped to the domain."""
    profile_x: np.ndarray | None
    profile_z: np.ndarray | None
    boxes: tuple

    @property
    def has_profile(self) -> bool:
        return self.profile_x is not None


def has_solids(config: Config) -> bool:
    return not config.flat_bed


def solids(config: Config) -> Solids:
    lower, upper = np.asarray(config.domain.lower, float), np.asarray(config.domain.upper, float)
    boxes = tuple(Box(np.maximum(np.asarray(o.lower, float), lower), np.minimum(np.asarray(o.upper, float), upper),
                      SLIP[o.wall]) for o in config.obstacles)
    if config.bed.profile is None:
        return Solids(None, None, boxes)
    vertices = np.asarray(config.bed.profile, dtype=float)
    return Solids(vertices[:, 0].copy(), vertices[:, -1].copy(), boxes)


def profile_height(x, s: Solids) -> np.ndarray:
    """The bed profile z(x), linear between its vertices."""
    return np.interp(x, s.profile_x, s.profile_z)


def distance_to_profile(points: np.ndarray, s: Solids) -> np.ndarray:
    """Euclidean distance from each point (N, 2) to the polyline."""
    best = np.full(len(points), np.inf)
    a = np.column_stack([s.profile_x[:-1], s.profile_z[:-1]])
    b = np.column_stack([s.profile_x[1:], s.profile_z[1:]])
    for start, end in zip(a, b):
        edge = end - start
        t = np.clip((points - start) @ edge / (edge @ edge), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(points - start - t[:, None] * edge, axis=1))
    return best


def box_distance(points: np.ndarray, box: Box) -> np.ndarray:
    """Signed distance from each point to the box: positive outside, minus the depth below its nearest face inside."""
    q = np.maximum(box.lower - points, points - box.upper)
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def penetration(points: np.ndarray, s: Solids) -> tuple[np.ndarray, np.ndarray]:
    """How deep each point lies inside a solid (0 outside all) [m], and which: -1 the bed profile, j box j."""
    depth, which = np.zeros(len(points)), np.full(len(points), -1)
    if s.has_profile:
        below = points[:, -1] < profile_height(points[:, 0], s)
        depth[below] = distance_to_profile(points[below], s)
    for j, box in enumerate(s.boxes):
        inside = -box_distance(points, box)
        deeper = inside > depth
        depth[deeper], which[deeper] = inside[deeper], j
    return depth, which


def outside_solids(config: Config, points: np.ndarray) -> np.ndarray:
    """True for each fluid lattice point that stays: above the profile and outside every box."""
    keep = np.ones(len(points), dtype=bool)
    if not has_solids(config):
        return keep
    s = solids(config)
    if s.has_profile:
        keep &= points[:, -1] > profile_height(points[:, 0], s)
    for box in s.boxes:
        keep &= box_distance(points, box) > 0.0
    if not keep.any():
        raise ConfigError(config.source, "fluid_blocks", "every fluid particle lies inside a solid "
                                                         "(below bed.profile or in [[obstacles]])")
    return keep


def _profile_walls(config: Config, derived, s: Solids) -> np.ndarray:
    dp, layers = derived.dp, derived.wall_layers
    lower, upper = config.domain.lower, config.domain.upper
    x = lower[0] + dp * (0.5 + np.arange(int(np.floor((upper[0] - lower[0]) / dp + 1e-9))))
    depth_rows = layers + int(np.ceil((s.profile_z.max() - s.profile_z.min()) / dp)) + 1
    k = np.arange(depth_rows)
    z = profile_height(x, s)[:, None] - dp * (0.5 + k)[None, :]
    points = np.column_stack([np.repeat(x, depth_rows), z.ravel()])
    within = (np.tile(k, len(x)) < layers) | (distance_to_profile(points, s) < layers * dp)
    return points[within]


def _box_walls(box: Box, derived) -> np.ndarray:
    dp, layers = derived.dp, derived.wall_layers
    axes, shells = [], []
    for lo, hi in zip(box.lower, box.upper):
        n = max(1, int(round((hi - lo) / dp)))
        axes.append(lo + (hi - lo) / n * (0.5 + np.arange(n)))
        shells.append((np.arange(n) < layers) | (np.arange(n) >= n - layers))
    grids = np.meshgrid(*axes, indexing="ij")
    shell = np.logical_or.reduce(np.meshgrid(*shells, indexing="ij"))
    return np.stack([g[shell] for g in grids], axis=1)


def solid_walls(config: Config, derived, wall_position: np.ndarray, wall_slip: np.ndarray):
    """The domain's wall particles (scenes._wall_particles) with the profile's layers in place of the z_min
    layers inside the domain's x range, and the boxes' layers; returns (position, slip)."""
    if not has_solids(config):
        return wall_position, wall_slip
    s = solids(config)
    lower, upper = config.domain.lower, config.domain.upper
    positions, slips = [wall_position], [wall_slip]
    if s.has_profile:
        x, z = wall_position[:, 0], wall_position[:, -1]
        z_min_layers = (z < lower[-1]) & (x > lower[0]) & (x < upper[0])
        positions, slips = [wall_position[~z_min_layers]], [wall_slip[~z_min_layers]]
        bed = _profile_walls(config, derived, s)
        positions.append(bed)
        slips.append(np.full(len(bed), SLIP[config.walls.z_min], np.int8))
    for j, box in enumerate(s.boxes):
        points = _box_walls(box, derived)
        keep = np.ones(len(points), dtype=bool)
        if s.has_profile:
            keep &= points[:, -1] >= profile_height(points[:, 0], s)
        for earlier in s.boxes[:j]:
            keep &= box_distance(points, earlier) > 0.0
        positions.append(points[keep])
        slips.append(np.full(int(keep.sum()), box.slip, np.int8))
    return np.concatenate(positions).reshape(-1, config.dim), np.concatenate(slips).astype(np.int8)


def local_bed(config: Config, derived) -> LocalBed | None:
    """The bed height z_b(x) for the drag and the mixing length (physics/local_bed.py), None on a flat bed or
    where neither is on. Nodes about dp/2 apart carry the profile; a box counts as bed (raises z_b to its top
    over its length) where it rests on the bed: nowhere along it a gap of more than dp/2 beneath it."""
    if not has_solids(config) or not (config.bed_drag.enabled or config.turbulence.model == "mixing_length"):
        return None
    s, dp = solids(config), derived.dp
    lower, upper = config.domain.lower, config.domain.upper
    n = max(2, int(np.ceil((upper[0] - lower[0]) / (0.5 * dp))) + 1)
    x = np.linspace(lower[0], upper[0], n)
    floor = (lambda x: profile_height(x, s)) if s.has_profile else (lambda x: np.full_like(np.asarray(x, float), lower[-1]))
    boxes = []
    for box in s.boxes:
        span = np.concatenate([[box.lower[0], box.upper[0]], x[(x > box.lower[0]) & (x < box.upper[0])]])
        if np.all(box.lower[-1] - floor(span) <= 0.5 * dp):
            boxes.append((float(box.lower[0]), float(box.upper[0]), float(box.upper[-1])))
    return LocalBed(x0=float(lower[0]), dx=float(x[1] - x[0]), heights=tuple(float(v) for v in floor(x)),
                    boxes=tuple(boxes))

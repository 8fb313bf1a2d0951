"""Drag of a rough bed of spheres on the fluid in the roughness zone 0 < z - z_b < Rd above the bed.

F_d = -1/2 Cd rho A_d u|u| on each particle in the zone, spread over the bed area it covers as the stress
tau_d = F_d / A_tau with A_d = dp (frontal area per unit width) and A_tau = ds dp, and added to the momentum
equation as (1/rho_a) (tau_d)_a; this gives the acceleration -Cd (A_d / A_tau) u|u| / 2.
The zone edge: a particle counts with the fraction of its height dp that lies inside the zone, so the
drag fades linearly over one particle spacing around z = Rd instead of switching on and off.
The bed z_b is the bed datum (a flat bed), or with ``local_bed`` the height of the bed directly below the particle,
an argument of the ti.funcs (physics/local_bed.py; a flat bed compiles as without it).

With ``bed_drag.area = "column"`` (a flat bed) a particle's frontal area is its share of the zone of its bed column
instead of dp: the acceleration is scaled by s = Rd w / sum_b f_b V_b, the zone's volume over the water's volume in
it (V_b = m/rho_b, f_b the fraction above; columns w ~ ds wide, bed_columns, each particle spread linearly over the
nearest two, four in 3D), at most MAX_COLUMN_SCALE. The drag per unit bed area is then that of a zone filled with
water, however many particles the zone holds, as in the 1D model (equilibrium.py), whose zone is a continuum.

With ``bed_drag.area = "layer"`` the water's volume is measured layer by layer in height as well: nodes
z_k = z_b + (k + 1/2) dp (k = 0 .. K-1, K = ceil(Rd/dp) + 1, the last at or above the zone's edge Rd + dp/2), each
particle spread linearly over the nearest two (hats phi_k, the lowest flat down to the bed, none above the top
node), and a particle's drag is the law's times sum_k phi_k(z) s_k with s_k = w dp / sum_b phi_k(z_b) V0, the
volume that water filling the column gives node k over the particles' at rho0 (V0 = m/rho0: the mass there, as
the 1D model's incompressible water; at most MAX_COLUMN_SCALE, 1 where a node holds none). A lattice of rows dp
apart at the nodes has s_k = 1, the drag per particle; particles crowded at the zone's top or thinned against the
bed are weighted as the filled zone's water there, so that how the particles fill the zone in height no longer
weights the drag (the quadrature of int f u|u| dz is that of evenly spaced rows).
"""
import math

import numpy as np
import taichi as ti


def drag_factor(drag_coefficient: float, sphere_diameter: float, dp: float) -> float:
    """Cd A_d / (2 A_tau) with A_d = dp and A_tau = ds dp: the drag acceleration is -factor f(z) u|u| [1/m]."""
    area_drag, area_bed = dp, sphere_diameter * dp
    return 0.5 * drag_coefficient * area_drag / area_bed


def make_zone_fraction(zone_thickness: float, dp: float, bed: float, local_bed: bool = False):
    """Return ti.func z -> the fraction of a particle's height dp inside the zone above the datum ``bed``, or with
    ``local_bed`` ti.func (z, z_b) -> the same above the local bed z_b (twin: ``zone_fraction``)."""
    inv_dp = 1.0 / dp

    @ti.func
    def fraction_above(z, bed_z):
        # f = clamp((Rd - (z - z_b - dp/2)) / dp, 0, 1), z - z_b above the bed: 1 inside, 0 above Rd + dp/2
        return ti.min(1.0, ti.max(0.0, (zone_thickness - (z - bed_z - 0.5 * dp)) * inv_dp))

    if local_bed:
        return fraction_above

    @ti.func
    def zone_fraction(z):
        return fraction_above(z, bed)

    return zone_fraction


def zone_fraction(z, zone_thickness: float, dp: float, bed=0.0) -> np.ndarray:
    """numpy twin of ``make_zone_fraction``: clamp((Rd - (z - bed - dp/2)) / dp, 0, 1), ``bed`` the datum or the
    local bed z_b(x) at each z (an array; physics/local_bed.bed_height). It divides by dp where
    the ti.func multiplies by 1/dp (the two differ in the last bit): the channel's stored regression results
    start from the equilibrium profile computed this way."""
    return np.clip((zone_thickness - (np.asarray(z, dtype=float) - bed - 0.5 * dp)) / dp, 0.0, 1.0)


def _make_drag_law(factor: float, streamwise_only: bool):
    """ti.func (velocity, f) -> -factor f |u| u, the drag on a particle with the fraction f of it in a rough zone;
    u the velocity, or its streamwise component only."""
    @ti.func
    def drag(velocity, f):
        u = velocity
        if ti.static(streamwise_only):
            u = ti.zero(velocity)
            u[0] = velocity[0]
        return -factor * f * u.norm() * u

    return drag


def make_bed_drag(drag_coefficient: float, zone_thickness: float, sphere_diameter: float, dp: float,
                  bed: float, streamwise_only: bool, dim: int, local_bed: bool = False):
    """Return ti.func (velocity, z) -> the drag acceleration over the flat bed ``bed``, or with ``local_bed``
    ti.func (velocity, z, z_b) -> the same over the local bed z_b."""
    drag = _make_drag_law(drag_factor(drag_coefficient, sphere_diameter, dp), streamwise_only)
    fraction = make_zone_fraction(zone_thickness, dp, bed, local_bed=True)

    if local_bed:
        @ti.func
        def bed_drag_over(velocity, z, bed_z):
            return drag(velocity, fraction(z, bed_z))

        return bed_drag_over

    @ti.func
    def bed_drag_acceleration(velocity, z):
        return drag(velocity, fraction(z, bed))

    return bed_drag_acceleration


# bed_drag.area = column: a column whose zone holds less than half the water it would hold filled is not scaled
# further (a bed drying out, a column the water has not reached)
MAX_COLUMN_SCALE = 2.0


def bed_columns(lower, upper, sphere_diameter: float) -> tuple[tuple[int, ...], tuple[float, ...]]:
    """bed_drag.area = column: the columns of the bed along each horizontal axis (x; x and y in 3D), as close to
    one sphere diameter wide as a whole number of them tiles the domain: (counts, widths)."""
    counts = tuple(max(1, int(round((hi - lo) / sphere_diameter))) for lo, hi in zip(lower[:-1], upper[:-1]))
    return counts, tuple((hi - lo) / n for lo, hi, n in zip(lower[:-1], upper[:-1], counts))


def drag_layers(zone_thickness: float, dp: float) -> int:
    """bed_drag.area = layer: the number K = ceil(Rd/dp) + 1 of layer nodes (k + 1/2) dp above the bed, so that the
    top node lies at or above the zone's edge Rd + dp/2 and every particle with part of it in the zone lies
    between two nodes."""
    return int(math.ceil(zone_thickness / dp - 1e-9)) + 1


def make_side_wall_drag(drag_coefficient: float, zone_thickness: float, sphere_diameter: float, dp: float,
                        faces: tuple, streamwise_only: bool):
    """Return ti.func (velocity, y) -> the drag acceleration of rough side walls (3D): the bed's drag law applied in a
    zone of thickness Rd beside each face, as the rough bed and side walls of Gabreil et al. (2019). ``faces``:
    (y_face, sign) pairs, sign +1 where the fluid lies at y > y_face (the y_min wall), -1 at y < y_face (y_max);
    the fraction of a particle inside each zone is the bed's (twin: ``side_wall_fraction``)."""
    drag = _make_drag_law(drag_factor(drag_coefficient, sphere_diameter, dp), streamwise_only)
    fraction = make_zone_fraction(zone_thickness, dp, 0.0, local_bed=True)

    @ti.func
    def side_wall_drag(velocity, y):
        f = 0.0
        for k in ti.static(range(len(faces))):
            f += fraction(faces[k][1] * (y - faces[k][0]), 0.0)  # the distance from the face, as a height above it
        return drag(velocity, f)

    return side_wall_drag


def side_wall_fraction(y, zone_thickness: float, dp: float, faces: tuple) -> np.ndarray:
    """numpy twin of the fraction in ``make_side_wall_drag``: the sum over the faces of zone_fraction of the
    distance from each."""
    y = np.asarray(y, dtype=float)
    return sum(zone_fraction(sign * (y - face), zone_thickness, dp) for face, sign in faces)

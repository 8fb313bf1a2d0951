"""Drag of a rough bed of spheres on the fluid in the roughness zone 0 < z < Rd above the bed datum.

F_d = -1/2 Cd rho A_d u|u| on each particle in the zone, spread over the bed area it covers as the stress
tau_d = F_d / A_tau with A_d = dp (frontal area per unit width) and A_tau = ds dp, and added to the momentum
equation as (1/rho_a) (tau_d)_a; this gives the acceleration -Cd (A_d / A_tau) u|u| / 2.
The zone edge: a particle counts with the fraction of its height dp that lies inside the zone, so the
drag fades linearly over one particle spacing around z = Rd instead of switching on and off.
"""
import taichi as ti


def make_bed_drag(drag_coefficient: float, zone_thickness: float, sphere_diameter: float, dp: float,
                  bed: float, streamwise_only: bool, dim: int):
    area_drag, area_bed = dp, sphere_diameter * dp
    factor = 0.5 * drag_coefficient * area_drag / area_bed
    inv_dp = 1.0 / dp

    @ti.func
    def zone_fraction(z):
        return ti.min(1.0, ti.max(0.0, (zone_thickness - (z - bed - 0.5 * dp)) * inv_dp))

    @ti.func
    def bed_drag_acceleration(velocity, z):
        u = velocity
        if ti.static(streamwise_only):
            u = ti.zero(velocity)
            u[0] = velocity[0]
        return -factor * zone_fraction(z) * u.norm() * u

    return bed_drag_acceleration

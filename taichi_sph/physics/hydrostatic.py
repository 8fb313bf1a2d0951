"""Hydrostatic pressure split for channel flows: p = p_h(z) + p'.

The weight of the water is carried by the exact hydrostatic Tait pressure below the still-water level z_s,
    p_h(z) = B ((1 + (1 - 1/gamma) rho0 |g_z| (z_s - z) / B)^(gamma/(gamma-1)) - 1),
    rho_h(z) = rho0 (1 + p_h/B)^(1/gamma)          (dp_h/dz = -rho_h |g_z|, integrated exactly),
whose gradient enters the momentum equation as the body force -grad(p_h)/rho_a = rho_h(z_a) |g_z| / rho_a e_z;
only p' = p_Tait(rho) - p_h(z) is discretised with SPH pair forces. In a uniform flow the bed shear stress is
a few thousandths of the bed pressure (rho g S0 H against rho g H), and the pair forces of the full pressure
on a sheared, slightly anisotropic particle arrangement carry a spurious shear stress of that order; the split
removes it (measured: README, "Hydrostatic split").
"""
import taichi as ti


def make_hydrostatic(rho0: float, B: float, gamma: float, g_z: float, surface: float, dim: int):
    g = abs(g_z)
    a = (1.0 - 1.0 / gamma) * rho0 * g / B
    p_exponent = gamma / (gamma - 1.0)
    rho_exponent = 1.0 / (gamma - 1.0)

    @ti.func
    def hydrostatic_pressure(z):
        """p_h(z) below the still-water level, zero above it."""
        return B * (ti.pow(1.0 + a * ti.max(surface - z, 0.0), p_exponent) - 1.0)

    @ti.func
    def hydrostatic_acceleration(z, rho):
        """-grad(p_h)/rho: points up and cancels gravity's normal component where rho = rho_h(z); zero above
        the still-water level, so a particle thrown out of the water has its full weight."""
        acc = ti.Vector.zero(float, dim)
        if z < surface:
            acc[dim - 1] = rho0 * ti.pow(1.0 + a * (surface - z), rho_exponent) * g / rho
        return acc

    return hydrostatic_pressure, hydrostatic_acceleration

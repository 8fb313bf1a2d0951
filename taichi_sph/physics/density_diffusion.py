"""delta-SPH density diffusion added to the continuity equation (fluid-fluid pairs only).

Molteni & Colagrossi (2009), eq. 9: D_a = delta h c0 sum_b 2 (rho_a - rho_b) (r_ab . grad_a W_ab) / (|r_ab|^2 + eta^2) V_b.
Fourtakas et al. (2019), eq. 11: the hydrostatic part of rho_a - rho_b is removed first,
rho_ab^H = rho0 ((1 + rho0 g_z (z_a - z_b) / B)^(1/gamma) - 1), so that still water stays in balance; we use
its first-order form rho0 g_z (z_a - z_b) / c0^2 (B = c0^2 rho0 / gamma; the neglected term is of relative size
rho0 g dz / B < 1e-3 for neighbours), which saves a pow per pair. The
hydrostatic part uses the gravity component along the last axis (bed-normal in a sloped channel), since
only that component is balanced by pressure.
"""
import taichi as ti


def make_density_diffusion(model: str, delta: float, h: float, c0: float, eta2: float, mass: float,
                           rho0: float, g_z: float, dim: int):
    coefficient = 2.0 * delta * h * c0 * mass
    hydrostatic = model == "fourtakas"
    hydrostatic_slope = rho0 * g_z / (c0 * c0)

    @ti.func
    def density_diffusion_rate(rho_a, rho_b, r_ab, r2, grad_w):
        drho = rho_a - rho_b
        if ti.static(hydrostatic):
            drho -= hydrostatic_slope * r_ab[dim - 1]
        return coefficient * drho * r_ab.dot(grad_w) / ((r2 + eta2) * rho_b)

    return density_diffusion_rate

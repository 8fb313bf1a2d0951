"""Turbulent sub-particle-scale (SPS) stress: an eddy viscosity from the resolved strain rate.

tau/rho = 2 nu_t S - (2/3) k I  (Dalrymple & Rogers 2006, eq. 9), enters the momentum equation as
sum_b m_b (tau_a/rho_a^2 + tau_b/rho_b^2) . grad_a W_ab (their eq. 12). The velocity gradient is the
kernel-corrected SPH estimate grad v_a = G_a M_a^-1 with G_a = sum_b V_b (v_b - v_a) (x) grad_a W_ab and
M_a = sum_b V_b (x_b - x_a) (x) grad_a W_ab (Bonet & Lok 1999), exact for linear velocity fields; where M_a is
nearly singular (det < 0.25, at the free surface) the uncorrected G_a is used.
"""
import math

import taichi as ti

C_MU = 0.09  # k-epsilon constant: local equilibrium gives k = nu_t |S| / sqrt(C_mu)


def make_eddy_viscosity(model: str, *, kappa: float, z0: float, bed: float, strain: str, cs: float,
                        filter_width: float, isotropic_constant: float, dim: int):
    """Return ti.func (grad_v, z, surface) -> (nu_t, k, l_m) for the chosen closure."""
    inv_sqrt_cmu = 1.0 / math.sqrt(C_MU)
    smag = (cs * filter_width) ** 2
    iso = isotropic_constant * filter_width ** 2

    @ti.func
    def strain_magnitude(grad_v):
        s = 0.5 * (grad_v + grad_v.transpose())
        return s, ti.sqrt(2.0 * (s * s).sum())

    if model == "mixing_length":
        @ti.func
        def eddy_viscosity(grad_v, z, surface):
            # Prandtl mixing length with the Nezu & Rodi (1986) damping towards the surface:
            # l_m = kappa (z - z0) sqrt(1 - (z - z0) / (z_s - z0)); zero below the zero reference z0
            s, s_mag = strain_magnitude(grad_v)
            zeta = z - bed - z0
            depth = surface - bed - z0
            l_m = 0.0
            if zeta > 0.0 and depth > 0.0:
                l_m = kappa * zeta * ti.sqrt(ti.max(0.0, 1.0 - zeta / depth))
            rate = s_mag
            if ti.static(strain == "du_dz"):
                rate = ti.abs(grad_v[0, dim - 1])
            nu_t = l_m * l_m * rate
            return s, nu_t, nu_t * s_mag * inv_sqrt_cmu, l_m
    else:
        @ti.func
        def eddy_viscosity(grad_v, z, surface):
            # Smagorinsky (1963): nu_t = (Cs Delta)^2 |S|; k = C_I Delta^2 |S|^2 (Yoshizawa 1986)
            s, s_mag = strain_magnitude(grad_v)
            return s, smag * s_mag, iso * s_mag * s_mag, 0.0

    return eddy_viscosity


@ti.func
def turbulent_acceleration(mass, stress_a, rho_a, stress_b, rho_b, grad_w):
    """sum term m_b (tau_a/rho_a^2 + tau_b/rho_b^2) . grad W, with stress = tau/rho (kinematic)."""
    return mass * (stress_a / rho_a + stress_b / rho_b) @ grad_w

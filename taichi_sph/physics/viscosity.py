"""Viscous terms of the momentum equation.

Both take the pair's 1 / (rho_a + rho_b) and 1 / (|r_ab|^2 + eta^2), which the force pass computes once per pair.
"""
import taichi as ti


def make_laminar(nu0: float):
    """Lo & Shao (2002), eq. 9: sum_b m_b 4 nu0 / (rho_a + rho_b) (r_ab . grad W_ab) / (|r_ab|^2 + eta^2) u_ab."""
    four_nu = 4.0 * nu0

    @ti.func
    def laminar_acceleration(mass, inv_rho_sum, inv_r2, r_ab, grad_w, u_ab):
        return mass * four_nu * inv_rho_sum * r_ab.dot(grad_w) * inv_r2 * u_ab

    return laminar_acceleration


def make_artificial(alpha: float, c0: float, h: float):
    """Monaghan (1992), eq. 4.1-4.2: -sum_b m_b Pi_ab grad W_ab, Pi_ab = -alpha c0 mu_ab / rho_ab, approaching pairs only."""

    @ti.func
    def artificial_acceleration(mass, inv_rho_sum, inv_r2, r_ab, grad_w, u_ab):
        acc = ti.zero(grad_w)
        ur = u_ab.dot(r_ab)
        if ur < 0.0:
            mu = h * ur * inv_r2
            pi_ab = -alpha * c0 * mu * 2.0 * inv_rho_sum  # rho_ab = (rho_a + rho_b) / 2
            acc = -mass * pi_ab * grad_w
        return acc

    return artificial_acceleration

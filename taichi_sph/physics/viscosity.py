"""Viscous terms of the momentum equation."""
import taichi as ti


def make_laminar(nu0: float, eta2: float):
    """Lo & Shao (2002), eq. 9: sum_b m_b 4 nu0 / (rho_a + rho_b) (r_ab . grad W_ab) / (|r_ab|^2 + eta^2) u_ab."""
    four_nu = 4.0 * nu0

    @ti.func
    def laminar_acceleration(mass, rho_a, rho_b, r_ab, r2, grad_w, u_ab):
        return mass * four_nu / (rho_a + rho_b) * r_ab.dot(grad_w) / (r2 + eta2) * u_ab

    return laminar_acceleration


def make_artificial(alpha: float, c0: float, h: float, eta2: float):
    """Monaghan (1992), eq. 4.1-4.2: -sum_b m_b Pi_ab grad W_ab, Pi_ab = -alpha c0 mu_ab / rho_ab, approaching pairs only."""

    @ti.func
    def artificial_acceleration(mass, rho_a, rho_b, r_ab, r2, grad_w, u_ab):
        acc = ti.zero(grad_w)
        ur = u_ab.dot(r_ab)
        if ur < 0.0:
            mu = h * ur / (r2 + eta2)
            pi_ab = -alpha * c0 * mu / (0.5 * (rho_a + rho_b))
            acc = -mass * pi_ab * grad_w
        return acc

    return artificial_acceleration

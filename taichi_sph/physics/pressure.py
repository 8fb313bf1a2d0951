"""Symmetric pressure gradient (Monaghan 1992, eq. 3.3): -sum_b m_b (p_a/rho_a^2 + p_b/rho_b^2) grad_a W_ab."""
import taichi as ti


@ti.func
def pressure_term(p, rho):
    """p / rho^2, one per particle (the pressure pass stores it)."""
    return p / (rho * rho)


@ti.func
def pressure_acceleration(mass, term_a, term_b, grad_w):
    """From the two particles' pressure_term values."""
    return -mass * (term_a + term_b) * grad_w

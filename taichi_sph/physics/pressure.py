"""Symmetric pressure gradient (Monaghan 1992, eq. 3.3): -sum_b m_b (p_a/rho_a^2 + p_b/rho_b^2) grad_a W_ab."""
import taichi as ti


@ti.func
def pressure_acceleration(mass, p_a, rho_a, p_b, rho_b, grad_w):
    return -mass * (p_a / (rho_a * rho_a) + p_b / (rho_b * rho_b)) * grad_w

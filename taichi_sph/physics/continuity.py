"""Continuity equation (Monaghan 1992, eq. 2.6): d rho_a / dt = sum_b m_b (v_a - v_b) . grad_a W_ab."""
import taichi as ti


@ti.func
def continuity_rate(mass, v_ab, grad_w):
    return mass * v_ab.dot(grad_w)

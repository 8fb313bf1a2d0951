"""Pressure gradient of the momentum equation, three forms (numerics.pressure_gradient).

- symmetric (Monaghan 1992, eq. 3.3): -sum_b m_b (p_a/rho_a^2 + p_b/rho_b^2) grad_a W_ab
- corrected (Bonet & Lok 1999, CMAME 180, the corrected gradient L_a grad_a W_ab applied to the difference form):
  -(1/rho_a) sum_b V_b (p_b - p_a) L_a grad_a W_ab, exact for a linear pressure on any neighbourhood where M is
  invertible
- renormalised: -sum_b m_b (s_a p_a/rho_a^2 + s_b p_b/rho_b^2) grad_a W_ab, s_a = dim / tr(M_a) kept within 5% of
  1: each particle's pressure term renormalised by the scalar second moment of its own neighbourhood, which
  removes a lattice's moment (0.96-1.03) but leaves a free surface's truncated support (its p = 0 condition). The pair force stays
  antisymmetric and along r_ab, so linear and angular momentum are conserved; it is exact for a linear
  pressure where M is isotropic (a lattice of any spacing, a flat free surface) and the volumes m/rho fill the
  lattice (a tensor L_a in this form would turn the pair force off r_ab and break angular momentum)
L_a = M_a^-1, M_a = sum_b V_b (x_b - x_a) (x) grad_a W_ab: the kernel correction (passes.py, pressure pass).
"""
import taichi as ti


@ti.func
def pressure_term(p, rho):
    """p / rho^2, one per particle (the pressure pass stores it)."""
    return p / (rho * rho)


@ti.func
def pressure_acceleration(mass, term_a, term_b, grad_w):
    """From the two particles' pressure_term values."""
    return -mass * (term_a + term_b) * grad_w


@ti.func
def corrected_acceleration(volume_b, p_a, p_b, rho_a, correction_a, grad_w):
    """The corrected difference form (module docstring), one pair."""
    return -(volume_b * (p_b - p_a) / rho_a) * (correction_a @ grad_w)


@ti.func
def renormalised_acceleration(mass, term_a, term_b, scale_a, scale_b, grad_w):
    """The renormalised form (module docstring), one pair, from the pressure_term values."""
    return -mass * (term_a * scale_a + term_b * scale_b) * grad_w

"""Tait equation of state (Monaghan 1994; Batchelor 1967): p = B ((rho/rho0)^gamma - 1) + p_bg."""
import taichi as ti


def make_eos(rho0: float, B: float, gamma: float, background: float):
    inv_rho0 = 1.0 / rho0
    inv_gamma = 1.0 / gamma
    inv_B = 1.0 / B

    @ti.func
    def pressure(rho):
        return B * (ti.pow(rho * inv_rho0, gamma) - 1.0) + background

    @ti.func
    def density(p):
        # inverse Tait; the argument is floored so that a strong suction cannot give a negative density
        return rho0 * ti.pow(ti.max((p - background) * inv_B + 1.0, 1e-3), inv_gamma)

    return pressure, density

"""Tait equation of state (Monaghan 1994; Batchelor 1967): p = B ((rho/rho0)^gamma - 1) + p_bg."""
import taichi as ti


def make_eos(rho0: float, B: float, gamma: float, background: float):
    inv_rho0 = 1.0 / rho0
    inv_gamma = 1.0 / gamma
    inv_B = 1.0 / B

    by_multiplication = float(gamma).is_integer() and 1 <= gamma <= 16
    integer_gamma = int(gamma) if by_multiplication else 0

    @ti.func
    def power_gamma(x):
        y = x
        if ti.static(not by_multiplication):
            y = ti.pow(x, gamma)
        else:  # x^gamma by multiplications (gamma = 7 by default): a pow costs ten times as much
            for _ in ti.static(range(integer_gamma - 1)):
                y *= x
        return y

    @ti.func
    def pressure(rho):
        return B * (power_gamma(rho * inv_rho0) - 1.0) + background

    @ti.func
    def density(p):
        # inverse Tait; the argument is floored so that a strong suction cannot give a negative density
        return rho0 * ti.pow(ti.max((p - background) * inv_B + 1.0, 1e-3), inv_gamma)

    return pressure, density

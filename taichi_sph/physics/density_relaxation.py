"""Kernel-sum density relaxation: the continuity density held to the particles' own arrangement inside the water.

The continuity equation follows each pair's approach exactly (d/dt sum_b m_b W_ab = sum_b m_b v_ab . grad_a W_ab),
so a particle keeps whatever difference between its density rho_a and the kernel sum of its neighbours it
carries. At a free surface that difference is large: a surface particle has rho ~ rho0 over a truncated support.
Where a roller folds the surface into the water, the folded-in particles keep it, their pressure pushes their
new neighbours apart until rho is back at rho0, and the water stays opened up: its volume m / rho no longer
fills the space it takes (the kernel sum C_a = sum_b V_b W_ab, V_b = m_b / rho_b, falls below a lattice's;
docs/boundaries.md, "Three readings of the depth"). This term relaxes rho_a towards that arrangement,

    d rho_a / dt += w_a rho_a (C_a / C_0 - 1) / tau,

with C_0 the kernel sum of a full support on the case's own lattice at rho0 (scenes.lattice_kernel_sum: water
at rest on it feels nothing), tau a number of acoustic times h / c0, and the weight w_a = max(0, 1 - |grad C_a| h / G_SURFACE), which is 1 inside the
water and falls to 0 within a particle spacing of a free surface, whose truncated support is not an opened
arrangement (a square lattice at h = 1.3 dp: the first row below the surface has |grad C| h = 0.045 and C
0.5% short, the rows below it a full support). An opened patch (C_a < C_0) loses density, so its pressure
falls and its neighbours close in; a compacted one gains it. This is the summation density's consistency
(Monaghan 1992, eq. 2.3: rho_a = sum_b m_b W_ab) brought in as a slow relaxation, so that the free surface
keeps the continuity equation's p = 0.
"""
import taichi as ti

# |grad C| h at which the weight reaches 0: the first row under a free surface (0.045 at h = 1.3 dp, 0.12 at
# 1.5 dp) is relaxed at most a tenth as fast as the interior
G_SURFACE = 0.05


def make_relaxation(reference: float, acoustic_times: float, h: float, c0: float):
    """ti.func (rho_a, C_a, |grad C_a|) -> the relaxation's d rho_a / dt."""
    inv_tau = c0 / (acoustic_times * h)
    inv_reference = 1.0 / reference
    gradient_scale = h / G_SURFACE

    @ti.func
    def relaxation_rate(rho, kernel_sum, gradient_norm):
        weight = ti.max(0.0, 1.0 - gradient_norm * gradient_scale)
        return weight * rho * (kernel_sum * inv_reference - 1.0) * inv_tau

    return relaxation_rate

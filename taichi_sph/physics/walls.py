"""Wall boundary of Adami, Hu & Adams (2012, J. Comput. Phys. 231): layers of fixed wall particles whose
pressure and velocity are extrapolated from the fluid around them every step."""
import taichi as ti


@ti.func
def wall_pressure(sum_w, sum_pw, sum_rho_g_r_w, floor_pressure):
    """Eq. 27 for a wall at rest: p_w = (sum_f p_f W_wf + g . sum_f rho_f r_wf W_wf) / sum_f W_wf.

    Suction is not extrapolated into the wall: p_w >= floor_pressure (the background pressure), which keeps
    free-surface particles from sticking to walls.
    """
    p = floor_pressure
    if sum_w > 0.0:
        p = ti.max((sum_pw + sum_rho_g_r_w) / sum_w, floor_pressure)
    return p


@ti.func
def wall_velocity(fluid_average, slip):
    """Eq. 22-23 for a wall at rest: no-slip (slip == 0) mirrors the fluid velocity, v_w = 2*0 - v~;
    free slip (slip == 1) copies it, so the wall exerts no shear."""
    return -fluid_average if slip == 0 else fluid_average

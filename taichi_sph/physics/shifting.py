"""Fickian particle shifting with a free-surface treatment.

A sheared WCSPH flow leaves its particles in a disordered, anisotropic arrangement (lanes and clumps) on which
the pair operators are less accurate. Shifting moves each particle a little down the gradient of the particle
concentration C_a = sum_b V_b W_ab (fluid and wall neighbours), which evens the arrangement out:

- the shift: dr_a = -A h U dt grad C_a (Lind et al. 2012, J. Comput. Phys. 231; the diffusion
  coefficient D = A h U dt of Skillen et al. 2013, Comput. Methods Appl. Mech. Eng. 265, with U the
  largest fluid speed of the step rather than each particle's own, so that the slow fluid near a bed, where
  the shear disorders the arrangement most, is shifted as much as the rest), at most ``MAX_SHIFT`` dp a step;
- the particle's velocity and density are carried to the new place to first order, v += (grad v) dr and
  rho += (grad rho) . dr, with the Bonet & Lok (1999) corrected gradients (Lind et al. 2012);
- a free surface's truncated support looks like a concentration gradient: a free-surface particle (Marrone
  et al. 2010, J. Comput. Phys. 229: the smallest eigenvalue of M at most 0.2, or
  at most 0.75 and no neighbour in the umbrella around the normal n = -L grad C / |L grad C|) is not shifted;
  a particle with free-surface particles within its support is shifted only along the surface, the component
  along their kernel-weighted mean normal removed (Sun et al. 2017, Comput. Methods Appl. Mech. Eng. 315); and a
  particle near the surface (those, and any whose eigenvalue is at most 0.75) never moves along its own
  outward normal, so that a surface particle the test misses is not pushed out of the water.
"""
import math

import taichi as ti

MAX_SHIFT = 0.05  # the largest shift of one step, in particle spacings (it enters the neighbour list's skin)
# the smallest eigenvalue lambda of M = sum_b V_b (x_b - x_a) (x) grad_a W_ab: at most SURFACE_MOMENT, a particle
# is on the free surface (a splash or a thin sheet); above INTERIOR_MOMENT it is inside the fluid; in between
# the umbrella test decides (Marrone et al. 2010: 0.2 and 0.75)
SURFACE_MOMENT = 0.2
INTERIOR_MOMENT = 0.75


def shift_factor(coefficient: float, h: float) -> float:
    """A h: the shift is -A h U dt grad C [m^2 / (m/s) / s]."""
    return coefficient * h


def make_umbrella_test(h: float):
    """ti.func (x_ji, n) -> 1 when neighbour j at x_ji = x_j - x_i lies in particle i's umbrella around its
    normal n: within h of T = x_i + h n if |x_ji| >= sqrt(2) h, else inside the square |(x_ji - h n) . n| +
    |the rest of x_ji - h n| < h (Marrone et al. 2010). No neighbour there: i is on the surface."""
    root2_h = math.sqrt(2.0) * h

    @ti.func
    def in_umbrella(x_ji, n):
        d = x_ji - h * n
        along = d.dot(n)
        inside = 0
        if x_ji.norm() >= root2_h:
            if d.norm() < h:
                inside = 1
        elif ti.abs(along) + (d - along * n).norm() < h:
            inside = 1
        return inside

    return in_umbrella


@ti.func
def limited(shift, max_length):
    """shift, shortened to max_length if it is longer."""
    length = shift.norm()
    out = shift
    if length > max_length:
        out = shift * (max_length / length)
    return out


@ti.func
def along_surface(shift, normal_sum):
    """shift without its component along the unit vector of normal_sum (no change when normal_sum is 0)."""
    out = shift
    length = normal_sum.norm()
    if length > 0.0:
        n = normal_sum / length
        out = shift - shift.dot(n) * n
    return out


@ti.func
def not_outward(shift, normal):
    """shift without its component along the unit outward normal when that component points outward."""
    along = shift.dot(normal)
    out = shift
    if along > 0.0:
        out = shift - along * normal
    return out


@ti.func
def smallest_eigenvalue(m):
    """The smallest eigenvalue of the symmetric matrix m (2 x 2 or 3 x 3)."""
    values, _ = ti.sym_eig(m)
    return values.min()

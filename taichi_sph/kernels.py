"""Smoothing kernels with support radius 2h, as Taichi functions of the distance r.

Each kernel gives W(r) and F(r) = W'(r) / r, so that grad_a W_ab = r_ab F(|r_ab|).
"""

import math

import numpy as np
import taichi as ti

KERNELS = ("wendland_c2", "cubic_spline")


def normalisation(kernel: str, dim: int, h: float) -> float:
    if kernel == "wendland_c2":  # Wendland (1995); Dehnen & Aly (2012) Table 1, support 2h
        return {2: 7.0 / (4.0 * math.pi * h * h), 3: 21.0 / (16.0 * math.pi * h ** 3)}[dim]
    if kernel == "cubic_spline":  # Monaghan & Lattanzio (1985)
        return {2: 10.0 / (7.0 * math.pi * h * h), 3: 1.0 / (math.pi * h ** 3)}[dim]
    raise ValueError(f"unknown kernel {kernel!r}")


def kernel_values(kernel: str, dim: int, h: float, r):
    """W(r) with numpy, for r an array of distances (the same kernels as make_kernel's, for analysis and setup)."""
    q = np.asarray(r, dtype=float) / h
    if kernel == "wendland_c2":
        shape = np.clip(1.0 - 0.5 * q, 0.0, None) ** 4 * (2.0 * q + 1.0)
    else:
        shape = np.where(q < 1.0, 1.0 - 1.5 * q ** 2 + 0.75 * q ** 3, 0.25 * np.clip(2.0 - q, 0.0, None) ** 3)
    return normalisation(kernel, dim, h) * shape


def make_kernel(kernel: str, dim: int, h: float):
    """Return (W, F) ti.funcs for the chosen kernel; constants are baked in at compile time."""
    alpha = normalisation(kernel, dim, h)
    inv_h = 1.0 / h

    if kernel == "wendland_c2":
        @ti.func
        def W(r):
            q = r * inv_h
            w = 0.0
            if q < 2.0:
                t = 1.0 - 0.5 * q
                w = alpha * t * t * t * t * (2.0 * q + 1.0)  # alpha (1 - q/2)^4 (2q + 1)
            return w

        @ti.func
        def F(r):
            q = r * inv_h
            f = 0.0
            if q < 2.0:
                t = 1.0 - 0.5 * q
                f = -5.0 * alpha * t * t * t * inv_h * inv_h  # W'(r)/r = -5 alpha (1 - q/2)^3 / h^2
            return f
    else:
        @ti.func
        def W(r):
            q = r * inv_h
            w = 0.0
            if q < 1.0:
                w = alpha * (1.0 - 1.5 * q * q + 0.75 * q * q * q)
            elif q < 2.0:
                t = 2.0 - q
                w = alpha * 0.25 * t * t * t
            return w

        @ti.func
        def F(r):
            q = r * inv_h
            f = 0.0
            if q < 1.0:
                f = alpha * (-3.0 + 2.25 * q) * inv_h * inv_h  # (-3q + 9/4 q^2) / (q h^2)
            elif q < 2.0:
                t = 2.0 - q
                f = -0.75 * alpha * t * t * inv_h / ti.max(r, 1e-30)
            return f

    return W, F

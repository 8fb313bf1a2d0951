"""Lattice moments of the SPH gradient and Laplacian for each kernel and h/dp (the table of docs/physics.md,
"Kernel consistency on a lattice").

M_grad = -sum_b V_b z_b dW/dz_a and M_lap = 2 sum_b V_b (u_a - u_b) (r.grad W)/(r^2 + eta^2) for u = z^2/2,
at a particle of an infinite square or hexagonal lattice with one particle per dp^2 (dp = 1). Exact = 1.
    python benchmarks/lattice_consistency.py
"""
import math

import numpy as np
import taichi as ti

from taichi_sph.kernels import KERNELS, make_kernel

ti.init(arch=ti.cpu, default_fp=ti.f64)


def lattice(kind: str):
    if kind == "square":
        i, k = np.meshgrid(np.arange(-8, 9), np.arange(-8, 9), indexing="ij")
        x, z = i.ravel().astype(float), k.ravel().astype(float)
    else:
        dx = math.sqrt(2 / math.sqrt(3))
        k, i = np.meshgrid(np.arange(-8, 9), np.arange(-8, 9), indexing="ij")
        x, z = ((i + 0.5 * (k % 2)) * dx).ravel(), (k / dx).ravel()
    keep = x ** 2 + z ** 2 > 1e-12
    return x[keep], z[keep]


def moments(kernel: str, h_over_dp: float, kind: str) -> tuple[float, float]:
    _, F = make_kernel(kernel, 2, h_over_dp)
    x, z = lattice(kind)
    r = ti.field(ti.f64, len(x))
    f = ti.field(ti.f64, len(x))
    r.from_numpy(np.hypot(x, z))

    @ti.kernel
    def evaluate():
        for i in r:
            f[i] = F(r[i])

    evaluate()
    fr = f.to_numpy()
    r2 = x ** 2 + z ** 2
    grad = float(np.sum(z * z * fr))  # grad_a W_ab = r_ab F with r_ab = -(x_b, z_b)
    lap = float(2 * np.sum((-z ** 2 / 2) * r2 * fr / (r2 + 0.001 * h_over_dp ** 2)))
    return -grad if grad < 0 else grad, lap


if __name__ == "__main__":
    for kernel in KERNELS:
        for h in (1.2, 1.3, 1.35, 1.4, 1.5, 2.0):
            sg, sl = moments(kernel, h, "square")
            hg, hl = moments(kernel, h, "hexagonal")
            print(f"| {kernel}, {h:g} | {sg:.4f} | {sl:.4f} | {hg:.4f} | {hl:.4f} |")

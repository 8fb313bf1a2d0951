"""Smoothing kernels: unit integral, gradient = dW/dr, compact support."""
import numpy as np
import pytest
import taichi as ti

from taichi_sph.kernels import KERNELS, make_kernel


def sample(kernel, h, r, dim=2):
    W, F = make_kernel(kernel, dim, h)
    rf = ti.field(ti.f64, len(r))
    wf = ti.field(ti.f64, len(r))
    ff = ti.field(ti.f64, len(r))
    rf.from_numpy(r)

    @ti.kernel
    def run():
        for i in rf:
            wf[i] = W(rf[i])
            ff[i] = F(rf[i])

    run()
    return wf.to_numpy(), ff.to_numpy()


@pytest.mark.parametrize("kernel", KERNELS)
def test_kernel_integrates_to_one_in_2d(kernel):
    h = 0.7
    r = np.linspace(0.0, 2.2 * h, 20001)
    w, _ = sample(kernel, h, r)
    f = 2 * np.pi * r * w
    integral = np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(r))
    assert integral == pytest.approx(1.0, abs=1e-6)
    assert np.all(w[r >= 2 * h] == 0.0)


@pytest.mark.parametrize("kernel", KERNELS)
def test_kernel_integrates_to_one_in_3d(kernel):
    """The 3D normalisation (a 2D constant here would be off by a factor of order h)."""
    h = 0.7
    r = np.linspace(0.0, 2.2 * h, 20001)
    w, _ = sample(kernel, h, r, dim=3)
    f = 4 * np.pi * r * r * w
    integral = np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(r))
    assert integral == pytest.approx(1.0, abs=1e-6)
    assert np.all(w[r >= 2 * h] == 0.0)


@pytest.mark.parametrize("kernel", KERNELS)
def test_gradient_is_derivative(kernel):
    h = 0.7
    r = np.linspace(0.05, 1.95 * h, 4001)
    w, f = sample(kernel, h, r)
    dwdr = np.gradient(w, r)
    np.testing.assert_allclose((f * r)[5:-5], dwdr[5:-5], atol=1e-3 * np.abs(dwdr).max())

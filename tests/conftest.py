"""Shared fixtures. Taichi is initialised once for the whole session (ti.init resets every field)."""

import pytest



@pytest.fixture(scope="session", autouse=True)
def taichi_runtime():
    from taichi_sph.runtime import ensure_taichi

    ensure_taichi("cpu", None, "f64")

"""Shared fixtures. Taichi is initialised once for the whole session (ti.init resets every field).

Under pytest-xdist (pyproject.toml runs the suite in two worker processes) each worker, and the runs it starts as
subprocesses, keeps Taichi's offline kernel cache in a folder of its own: two processes that load or dump the one
cache at once fail its lock, and Taichi then prints warnings on stderr that the tests of a run's stderr would read.
"""
import os

import pytest

_WORKER = os.environ.get("PYTEST_XDIST_WORKER")
if _WORKER and "TI_OFFLINE_CACHE_FILE_PATH" not in os.environ:  # read by ti.init, here and in subprocesses
    os.environ["TI_OFFLINE_CACHE_FILE_PATH"] = os.path.join(os.path.expanduser("~"), ".cache", "taichi",
                                                            f"ticache-pytest-{_WORKER}")


@pytest.fixture(scope="session", autouse=True)
def taichi_runtime():
    from taichi_sph.runtime import ensure_taichi

    ensure_taichi("cpu", None, "f64")

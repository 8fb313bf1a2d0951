"""The one process-wide Taichi runtime. ``ti.init`` resets every field, so it runs once per setting."""
from __future__ import annotations

import os

os.environ.setdefault("TI_LOG_LEVEL", "warn")
import taichi as ti  # noqa: E402

ARCHS = {"cpu": ti.cpu, "cuda": ti.cuda, "vulkan": ti.vulkan, "gpu": ti.gpu}
_current: tuple | None = None


def ensure_taichi(arch: str = "cpu", threads: int | None = None, precision: str = "f64") -> None:
    """Initialise Taichi for these settings, unless it already runs with them."""
    global _current
    wanted = (arch, threads, precision)
    if _current == wanted:
        return
    kwargs = dict(arch=ARCHS[arch], default_fp=ti.f32 if precision == "f32" else ti.f64,
                  default_ip=ti.i32)
    if threads:
        kwargs["cpu_max_num_threads"] = int(threads)
    ti.init(**kwargs)
    _current = wanted

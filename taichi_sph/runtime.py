"""The one process-wide Taichi runtime. ``ti.init`` resets every field, so it runs once per setting."""
from __future__ import annotations

import contextlib
import os
import select
import subprocess
import sys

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


# Kept running by keep_cores_awake: a busy loop at the lowest scheduling priority (SCHED_IDLE) that ends when
# its parent does, checked every few milliseconds.
_SPINNER = """
import os, sys
parent = int(sys.argv[1])
try:
    os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
except (AttributeError, OSError):
    sys.exit(0)
sys.stdout.write("r")  # ready: from here on it runs only where nothing else would
sys.stdout.flush()
while os.getppid() == parent:
    for _ in range(100_000):
        pass
"""


@contextlib.contextmanager
def keep_cores_awake(threads: int | None, active: bool = True):
    """Keep the cores that the Taichi CPU threads use from going idle while the block runs.

    Taichi's CPU thread pool puts its workers to sleep between parallel loops, and a time step has several
    of them. Waking a worker on an idle core costs tens of microseconds on a workstation and up to a
    millisecond on a virtual machine, whose idle cores are handed back to the host. OpenMP codes avoid this
    by spinning while they wait (OMP_WAIT_POLICY=active); here one busy loop per thread runs at the lowest
    priority the kernel has (SCHED_IDLE, Linux): the scheduler runs it only on a core nothing else wants,
    and any other task, the solver's own threads first, preempts it at once. Measured on the 2-core VM of
    this project: 2-thread dam break at 24k particles 3.8 ms a step against 4.5 ms without (README, Speed).
    No-op when not ``active`` (``--wait passive``), with one thread, or where SCHED_IDLE does not exist.
    Yields the busy loops' process ids, once each has dropped to SCHED_IDLE.
    """
    count = os.cpu_count() if threads is None else threads
    if not active or count is None or count < 2 or not hasattr(os, "SCHED_IDLE"):
        yield []
        return
    spinners = [subprocess.Popen([sys.executable, "-c", _SPINNER, str(os.getpid())], stdin=subprocess.DEVNULL,
                                 stdout=subprocess.PIPE, stderr=subprocess.DEVNULL) for _ in range(count)]
    try:
        # wait (up to 5 s) until each has started and dropped to SCHED_IDLE: a starting interpreter runs at
        # normal priority and took tens of milliseconds of CPU from the block (a 40-step benchmark window
        # at 40k particles lasts 0.3 s)
        for p in spinners:
            if select.select([p.stdout], [], [], 5.0)[0]:
                p.stdout.read(1)
        yield [p.pid for p in spinners]
    finally:
        for p in spinners:
            p.kill()
        for p in spinners:
            p.wait()
            p.stdout.close()

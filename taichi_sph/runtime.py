"""The one process-wide Taichi runtime. ``ti.init`` resets every field, so it runs once per setting."""
from __future__ import annotations

import contextlib
import os
import select
import subprocess
import sys
import threading
import time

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
    _probe.clear()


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


def _thread_cpu_seconds() -> dict[int, float]:
    """Time on a CPU of each thread of this process (Linux: /proc/self/task/*/schedstat); {} elsewhere."""
    out = {}
    try:
        tids = os.listdir("/proc/self/task")
    except OSError:
        return out
    for tid in tids:
        try:
            with open(f"/proc/self/task/{tid}/schedstat") as f:
                out[int(tid)] = int(f.read().split()[0]) * 1e-9
        except (OSError, ValueError, IndexError):
            pass  # the thread has ended
    return out


_probe: dict = {}  # the threads worker_threads found, for the current runtime


def worker_threads(count: int) -> list[int]:
    """Thread ids of the ``count`` threads of Taichi's CPU thread pool, found as the threads other than this one
    that run a parallel loop (a probe loop run for 30 ms); [] if fewer than ``count`` of them ran it."""
    if "threads" not in _probe:
        values = ti.field(float, 1 << 16)

        @ti.kernel
        def spin():
            for i in values:
                x = values[i]
                for _ in range(64):
                    x = x * 0.5 + 1.0
                values[i] = x
        spin()  # compiles
        ti.sync()
        before, start = _thread_cpu_seconds(), time.perf_counter()
        while time.perf_counter() - start < 0.03:
            spin()
        ti.sync()
        after, me = _thread_cpu_seconds(), threading.get_native_id()
        ran = sorted(((after[t] - before.get(t, 0.0), t) for t in after if t != me), reverse=True)[:count]
        # each of them ran a good part of the probe (a thread that only woke now and then did not)
        _probe["threads"] = [t for busy, t in ran] if len(ran) == count and all(busy > 0.003 for busy, _ in ran) else []
    return _probe["threads"]


@contextlib.contextmanager
def _bound(threads: list[int], cpus: list[int]):
    """Thread k on cpus[k] while the block runs, then back where it may run otherwise."""
    kept = {}
    try:
        for t, cpu in zip(threads, cpus):
            kept[t] = os.sched_getaffinity(t)
            os.sched_setaffinity(t, {cpu})
    except OSError:  # a thread has gone, or binding is not allowed: leave placement to the system
        pass
    try:
        yield
    finally:
        for t, allowed in kept.items():
            with contextlib.suppress(OSError):
                os.sched_setaffinity(t, allowed)


@contextlib.contextmanager
def keep_cores_awake(threads: int | None, active: bool = True):
    """Keep the cores that the Taichi CPU threads use from going idle while the block runs.

    Taichi's CPU thread pool puts its workers to sleep between parallel loops, and a time step has several
    of them. Waking a worker on an idle core costs tens of microseconds on a workstation and up to a
    millisecond on a virtual machine, whose idle cores are handed back to the host. OpenMP codes avoid this
    by spinning while they wait (OMP_WAIT_POLICY=active); here one busy loop per thread runs at the lowest
    priority the kernel has (SCHED_IDLE, Linux): the scheduler runs it only on a core nothing else wants,
    and any other task, the solver's own threads first, preempts it at once. Measured on the 2-core VM of
    this project: 2-thread dam break at 24k particles 3.8 ms a step against 4.5 ms without (the headline's
    figures with and without it: docs/performance.md, "Idle cores (--wait)").
    No-op when not ``active`` (``--wait passive``), with one thread, or where SCHED_IDLE does not exist.
    Where the threads take every core the process may run on (--threads = the core count, or unset), each
    worker thread is also bound to a core of its own, and its busy loop with it, as OMP_PROC_BIND=true does:
    left to the scheduler, a woken worker often queued behind the other or the master thread on one core
    (2-core VM, 2 threads, blocks of steps bound and unbound in turn in one process, median of 12 each: 40k
    particles 7.8-8.4 ms a step bound against 9.0-9.2 unbound, 24k 3.4 against 3.9).
    Yields the busy loops' process ids, once each has dropped to SCHED_IDLE.
    """
    count = os.cpu_count() if threads is None else threads
    if not active or count is None or count < 2 or not hasattr(os, "SCHED_IDLE"):
        yield []
        return
    cpus = sorted(os.sched_getaffinity(0))
    workers = worker_threads(count) if count == len(cpus) and _current and _current[0] == "cpu" else []
    spinners = [subprocess.Popen([sys.executable, "-c", _SPINNER, str(os.getpid())], stdin=subprocess.DEVNULL,
                                 stdout=subprocess.PIPE, stderr=subprocess.DEVNULL) for _ in range(count)]
    try:
        if workers:
            for p, cpu in zip(spinners, cpus):
                with contextlib.suppress(OSError):
                    os.sched_setaffinity(p.pid, {cpu})
        # wait (up to 5 s) until each has started and dropped to SCHED_IDLE: a starting interpreter runs at
        # normal priority and took tens of milliseconds of CPU from the block (a 40-step benchmark window
        # at 40k particles lasts 0.3 s)
        for p in spinners:
            if select.select([p.stdout], [], [], 5.0)[0]:
                p.stdout.read(1)
        with _bound(workers, cpus):
            yield [p.pid for p in spinners]
    finally:
        for p in spinners:
            p.kill()
        for p in spinners:
            p.wait()
            p.stdout.close()

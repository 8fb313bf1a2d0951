"""The per-step maxima, sums and extents of the fluid, by name, in one pass over the particles.

The threads reduce fixed chunks of particles into rows of their own, then one thread combines the rows: the
same sums in the same order on any number of threads, and no atomics (the threads' atomic max/min on the same
few values contend: at 340k particles on 2 threads 74 ms against 3 ms serially). Maxima keep a NaN (Taichi
compiles with fast math, under which a plain maximum drops it, and the guardrails look for it). The results
are written straight into a numpy array (a kernel's return value costs ~60 us more to read).
"""

import math

import numpy as np
import taichi as ti

CHUNKS = 2048  # fixed chunks: the same sums on any number of threads; Taichi hands a thread at least 512
# iterations of a loop at a time, so fewer chunks would all go to one thread
MAXIMA = ("speed2", "acceleration2", "density_error")
SUMS = ("kinetic_energy", "velocity_x")


@ti.func
def is_nan(x):
    """x (an f64) is a NaN, tested on its bits: Taichi compiles with fast math, under which x != x is false."""
    bits = ti.bit_cast(x, ti.u64)
    return ((bits >> ti.u64(52)) & ti.u64(0x7FF)) == ti.u64(0x7FF) and (bits & ti.u64(0xFFFFFFFFFFFFF)) != ti.u64(0)


@ti.func
def max_keeping_nan(a, b):
    """max(a, b) of f64 values, and NaN if either is NaN (ti.max would drop it)."""
    out = a
    if not is_nan(a) and (b > a or is_nan(b)):  # a NaN, once in, stays
        out = b
    return out


@ti.data_oriented
class Reductions:
    """Entries, in this order: MAXIMA, SUMS, then per axis the minimum and maximum of the position, then of the
    velocity. ``serial``: one chunk on one thread (light loops on small runs)."""

    def __init__(self, particles, serial: bool):
        self.particles, self.dim, self.mass, self.rho0 = particles, particles.spec.dim, particles.spec.mass, particles.spec.rho0
        dim = self.dim
        self.names = MAXIMA + SUMS
        self.width = len(self.names) + 4 * dim
        self.position_at, self.velocity_at = len(self.names), len(self.names) + 2 * dim
        self.serial = serial
        self.chunks = 1 if serial else CHUNKS
        self.partial = ti.Vector.field(self.width, ti.f64, self.chunks)
        self.values = np.zeros(self.width)
        self.fresh = False  # True when ``values`` holds the reductions of the current state

    @ti.func
    def _start(self):
        r = ti.Vector.zero(ti.f64, self.width)
        for k in ti.static(range(self.dim)):
            for base in ti.static((self.position_at, self.velocity_at)):
                r[base + k] = 1e300
                r[base + self.dim + k] = -1e300
        return r

    @ti.func
    def _combine(self, r, x):
        for k in ti.static(range(len(MAXIMA))):
            r[k] = max_keeping_nan(r[k], x[k])
        for k in ti.static(range(len(MAXIMA), len(self.names))):
            r[k] += x[k]
        for k in ti.static(range(self.dim)):  # a NaN position comes with a NaN velocity: the speed keeps it
            for base in ti.static((self.position_at, self.velocity_at)):
                r[base + k] = ti.min(r[base + k], x[base + k])
                r[base + self.dim + k] = ti.max(r[base + self.dim + k], x[base + self.dim + k])
        return r

    @ti.func
    def reduce_into(self, out: ti.template()):
        """out = the entries over the active fluid."""
        p = self.particles
        dim = ti.static(self.dim)
        n = p.count[None]
        chunk = ti.max(1, (n + self.chunks - 1) // self.chunks)
        ti.loop_config(serialize=self.serial)
        for c in range(self.chunks):
            r = self._start()
            for i in range(c * chunk, ti.min((c + 1) * chunk, n)):
                v2 = ti.cast(p.velocity[i].norm_sqr(), ti.f64)
                x = ti.Vector.zero(ti.f64, self.width)
                x[0], x[1] = v2, ti.cast(p.acceleration[i].norm_sqr(), ti.f64)
                x[2] = ti.cast(ti.abs(p.density[i] / self.rho0 - 1.0), ti.f64)
                x[3], x[4] = 0.5 * self.mass * v2, ti.cast(p.velocity[i][0], ti.f64)
                for k in ti.static(range(dim)):
                    x[self.position_at + k] = x[self.position_at + dim + k] = ti.cast(p.position[i][k], ti.f64)
                    x[self.velocity_at + k] = x[self.velocity_at + dim + k] = ti.cast(p.velocity[i][k], ti.f64)
                r = self._combine(r, x)
            self.partial[c] = r
        ti.loop_config(serialize=True)
        for _ in range(1):
            r = self._start()
            for c in range(self.chunks):
                r = self._combine(r, self.partial[c])
            for k in ti.static(range(self.width)):
                out[k] = r[k]

    @ti.kernel
    def _reduce(self, out: ti.types.ndarray(dtype=ti.f64, ndim=1)):
        self.reduce_into(out)

    def compute(self) -> None:
        self._reduce(self.values)

    def named(self) -> dict:
        """The entries as a dict of floats (extents as arrays), from ``values``."""
        r, dim, n = self.values, self.dim, max(self.particles.n_fluid, 1)
        get = dict(zip(self.names, r[:len(self.names)].tolist()))
        return {
            "max_speed": math.sqrt(get["speed2"]) if get["speed2"] >= 0 else float("nan"),
            "max_acceleration": math.sqrt(get["acceleration2"]) if get["acceleration2"] >= 0 else float("nan"),
            "kinetic_energy": get["kinetic_energy"],
            "max_density_error": get["density_error"],
            "bulk_velocity": get["velocity_x"] / n,
            "position_min": r[self.position_at:self.position_at + dim].copy(),
            "position_max": r[self.position_at + dim:self.position_at + 2 * dim].copy(),
            "velocity_min": r[self.velocity_at:self.velocity_at + dim].copy(),
            "velocity_max": r[self.velocity_at + dim:self.velocity_at + 2 * dim].copy(),
        }

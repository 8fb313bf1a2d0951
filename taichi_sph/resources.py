"""What a run will take from the machine, known before anything is allocated: cores, memory and disk.

The memory estimate mirrors the Taichi fields that the solver's parts allocate: the particle state
(particles.py), the pair passes (passes.py), the reductions (reductions.py), the neighbour list
(neighbours.py) and its cell grid (grid.py) (bytes per particle from the precision, the dimension and the
effects the case uses), and adds what the frame writers copy.
Calibrated against the peak resident memory (VmHWM of /proc/self/status, one run per process, 1 thread,
taichi 1.7.4 CPU, 2D cases, time loops of 4-80 steps with 3 frames written, read after Simulation.run();
the 8M-particle dam break of issue 13 peaked at 4.7 GB, estimated 5.2 GB):

    case        particles   precision  formats     measured peak   estimate
    dam break       2,328   f64        hdf5,vtu         176 MB       173 MB
    dam break      24,231   f64        hdf5,vtu         186 MB       187 MB
    dam break     336,756   f64        hdf5,vtu         366 MB       382 MB
    dam break     336,756   f64        hdf5             301 MB       319 MB
    dam break     336,756   f32        hdf5,vtu         325 MB       338 MB
    dam break     336,756   f32        hdf5             265 MB       281 MB
    dam break   1,314,291   f64        hdf5,vtu         942 MB       992 MB
    nichols        20,609   f64        hdf5,vtu         193 MB       188 MB  (turbulence, hydrostatic split)

so within 6% from 2k to 1.3M particles (2D; 3D was not measured). The table was measured with a neighbour list
of fixed rows (1.5x the lattice's neighbours each, 292 B a particle of fields in f32 in all); the list's pool holds
what its rows can fill (neighbours.row_slots): 247 B a particle in f32 in the bench at 200k fluid particles, and the
estimates follow the fields.
tests/test_cli_polite.py re-measures one small case in a subprocess.
A fixed ~172 MB is the interpreter, numpy, h5py and the Taichi runtime with its first kernels.
"""
from __future__ import annotations

import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# measured: VmHWM of a 2,328-particle run (fields 0.8 MB) was 176 MB; the intercept of the larger runs 172 MB
BASE_BYTES = 172e6
# the frames' numpy copies: Particles.state() (run.h5 stores it as it is), and for VTU the 3-component points,
# vectors and connectivity meshio builds and compresses: measured 190 B a particle (f64) beside the 85 B of raw
# VTU data, i.e. 2.2 times it
VTU_COPY_FACTOR = 2.2


def usable_cores() -> int:
    """The cores this process may run on (its affinity mask where the system has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def available_memory() -> int | None:
    """Bytes this process can still get: MemAvailable of /proc/meminfo, lowered to a cgroup v2 memory limit
    where one is set; None where neither is known."""
    found = None
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    found = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    try:
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        used = Path("/sys/fs/cgroup/memory.current").read_text().strip()
        if limit != "max":
            room = int(limit) - int(used)
            found = room if found is None else min(found, room)
    except (OSError, ValueError):
        pass
    return found


def free_disk(directory: Path) -> tuple[Path, int] | tuple[None, None]:
    """(the nearest existing folder at or above ``directory``, its free bytes), or (None, None)."""
    probe = Path(directory).absolute()
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    try:
        return probe, shutil.disk_usage(probe).free
    except OSError:
        return None, None


def _real(precision: str) -> int:
    return 4 if precision == "f32" else 8


def neighbour_capacity(spec) -> int:
    """As Solver: the most neighbours a row may hold, 1.5x the neighbours of a uniform lattice within support +
    skin, + 3."""
    radius = (spec.support + spec.neighbour_skin * spec.support) / spec.dp
    lattice = math.pi * radius ** 2 if spec.dim == 2 else 4.0 / 3.0 * math.pi * radius ** 3
    return int(math.ceil(1.5 * lattice)) + 3


def fluid_region(spec) -> tuple[list, list]:
    """The box the fluid stays in: the domain, along x grown by the open boundaries' buffers."""
    lower, upper = list(spec.domain_lower), list(spec.domain_upper)
    if spec.has_open_boundaries:
        ob = spec.open_boundaries
        lower[0] -= ob.inflow_length + spec.support
        upper[0] += ob.outflow_length + spec.support
    return lower, upper


def neighbour_pool(spec, fluid_rows: int, walls=None, n_wall: int = 0) -> int:
    """Slots of the neighbour list's pool (neighbours.row_slots) for ``fluid_rows`` fluid slots and the wall
    particles at ``walls`` (positions); without them, ``n_wall`` walls each taken as one in the first layer."""
    from .neighbours import row_slots

    lower, upper = fluid_region(spec)
    if walls is None:  # first-layer walls: dp/2 beyond the bed
        walls = np.zeros((n_wall, spec.dim))
        walls[:, -1] = lower[-1] - 0.5 * spec.dp
    return row_slots(spec.dim, spec.support * (1.0 + spec.neighbour_skin), spec.mass / spec.rho0, fluid_rows,
                     walls, lower, upper, spec.periodic, spec.dp)


def field_bytes(spec, n: int, n_wall: int, walls=None) -> int:
    """Bytes of the per-particle Taichi fields of a Solver for ``n`` particles (``n_wall`` of them wall, at
    ``walls`` if given): its Particles, its neighbour list and its cell grid (what taichi_sph.bench.field_bytes
    counts over Solver.parts once they exist; the few fields of Passes and Reductions that do not grow with ``n``
    are left out)."""
    dim, real = spec.dim, _real(spec.precision)
    per = 3 * dim * real + 4 * real + 1  # position, velocity, acceleration; density, rate, pressure, term; kind
    if n_wall and spec.viscous:
        per += dim * real + 1  # wall_velocity, wall_slip
    if spec.hydrostatic_split is not None:
        per += real  # pair_pressure (p - p_h)
    previous = 3 * dim + 2  # the state a step starts from (Particles.previous_fields, particles.py)
    if spec.has_turbulence:
        per += real + 2 * dim * dim * real  # eddy viscosity, turbulent stress, velocity gradient
        previous += 1 + dim * dim
    if spec.has_mixing_length:
        per += real
        previous += 1
    per += previous * real
    per += 12  # the neighbour list's row starts, rooms and counts (i32)
    per += 8  # cell_of, sorted_index (i32)
    # the cell grid: cells support/2 wide over the domain grown by the wall layers, 3 i32 each
    cell = (spec.support + spec.neighbour_skin * spec.support) / 2
    margin = (spec.wall_layers + 1) * spec.dp
    cells = 1
    for lo, hi, p in zip(spec.domain_lower, spec.domain_upper, spec.periodic):
        length = (hi - lo) if p else (hi - lo) + 2 * margin
        cells *= max(1, int(math.floor(length / cell)))
    return n * per + 12 * cells + 4 * neighbour_pool(spec, n - n_wall, walls, n_wall)


def frame_bytes(config, spec, n: int) -> dict[str, int]:
    """Bytes of one frame: run.h5 (exact: the uncompressed state) and a VTU file (at most: meshio compresses
    with zlib; the dam break's frames came to a quarter of this)."""
    dim, real = spec.dim, _real(spec.precision)
    state = (3 * dim + 2) * real + 1  # position, velocity, acceleration, density, pressure; kind (i8)
    if spec.has_turbulence:
        state += 2 * real  # eddy viscosity, vorticity
    if spec.has_mixing_length:
        state += real
    out = {}
    if "hdf5" in config.output.formats:
        out["hdf5"] = n * state
    if "vtu" in config.output.formats:
        # points and vectors always 3-component float64 (2D is padded with zeros), connectivity and offsets int64,
        # cell types uint8
        per = 24 + 8 + 8 + 1
        for name in config.output.fields:
            per += {"velocity": 24, "acceleration": 24, "kind": 4, "speed": 8, "density_error": real}.get(name, real)
        out["vtu"] = n * per
    return out


def memory_bytes(config, spec, n: int, n_wall: int, walls=None) -> int:
    """Estimated peak resident memory of the run (see the calibration table above)."""
    frames = frame_bytes(config, spec, n)
    dim, real = spec.dim, _real(spec.precision)
    state = (3 * dim + 2) * real + 1 + (2 * real if spec.has_turbulence else 0) + (real if spec.has_mixing_length else 0)
    copies = n * state + VTU_COPY_FACTOR * frames.get("vtu", 0)
    return int(BASE_BYTES + field_bytes(spec, n, n_wall, walls) + copies)


def format_bytes(b: float) -> str:
    for unit, size in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if b >= size:
            return f"{b / size:.3g} {unit}"
    return f"{int(b)} B"


@dataclass
class Size:
    """The estimated size of a run, known before allocation."""

    particles: int
    memory: int
    frame: dict          # bytes of one frame per format
    frames: int          # frames the run writes: frame 0, one per output.interval, and one at time.end
    available: int | None  # memory this process can still get

    @property
    def disk(self) -> int:
        return self.frames * sum(self.frame.values())

    def report_line(self) -> str:
        per = ", ".join(f"{'HDF5' if k == 'hdf5' else 'VTU up to'} {format_bytes(v)}" for k, v in self.frame.items())
        avail = f"; {format_bytes(self.available)} available" if self.available is not None else ""
        return (f"  size: about {format_bytes(self.memory)} of memory (estimated{avail}); a frame: {per or 'nothing written'}; "
                f"{self.frames} frames: up to {format_bytes(self.disk)}")


def estimate(config, spec, n: int, n_wall: int, walls=None) -> Size:
    """``walls``: the wall particles' positions, once the scene is built (field_bytes)."""
    frames = int(math.ceil(config.time.end / config.output.interval - 1e-9)) + 1
    return Size(n, memory_bytes(config, spec, n, n_wall, walls), frame_bytes(config, spec, n), frames,
                available_memory())


class TooBig(Exception):
    """The run's memory estimate exceeds the memory available; the message names particles.spacing."""


def lattice_counts(config, dp: float, layers: int) -> tuple[int, int]:
    """Fluid and wall particles as scenes.build_scene lays them out (a hexagonal lattice differs by a few
    rows), counted without building them: the scene itself holds ~100 B a particle and its wall lattice spans
    the whole domain, so a spacing far too small would exhaust the memory while the scene is built."""
    fluid = sum(math.prod(max(1, int(math.floor((hi - lo) / dp + 1e-9))) for lo, hi in zip(b.lower, b.upper))
                for b in config.fluid_blocks)
    inside = [int(math.floor((hi - lo) / dp + 1e-9)) for lo, hi in zip(config.domain.lower, config.domain.upper)]
    grown = [n + layers * sum(getattr(config.walls, f"{ax}_{side}") != "none" for side in ("min", "max"))
             for n, ax in zip(inside, config.axes)]
    return fluid, math.prod(grown) - math.prod(inside)


def too_big(config, size: Size) -> str | None:
    """Why the run cannot start (one line naming particles.spacing), or None."""
    if size.available is None or size.memory <= size.available:
        return None
    return (f"{config.source}: particles.spacing: {config.particles.spacing:g} m gives {size.particles:,} particles, "
            f"an estimated {format_bytes(size.memory)} of memory, more than the {format_bytes(size.available)} "
            "available: raise particles.spacing (or --dp)")


def disk_warning(config, size: Size, out_dir: Path) -> str | None:
    """A one-line warning when the frames would not fit on the output folder's disk, or None."""
    where, free = free_disk(out_dir)
    if free is None or size.disk <= free:
        return None
    return (f"warning: {size.frames} frames of up to {format_bytes(sum(size.frame.values()))} each may need "
            f"{format_bytes(size.disk)}, more than the {format_bytes(free)} free on {where}: raise output.interval or "
            "particles.spacing, or write fewer output.formats")

"""Dynamic cell grid for neighbour search: count, exclusive scan, fill; periodic axes wrap.

Cells are at least half the search radius wide, so every neighbour of a particle lies in the 5^dim cells
around its own (half-width cells visit 6.25 r^2 of area in 2D against 9 r^2 for full-width ones). The
neighbour list (neighbours.py) rebuilds the grid when it rebuilds itself. Scan and fill run serially,
which keeps the order of particles within a cell, and so every neighbour sum, deterministic run to run.
"""

import math

import taichi as ti

# light per-particle loops run serially below this many particles (bench, dam break, f64, 2 threads, median of
# 5 runs: at 46k particles the integration took 1.2 ms a step serially against 1.6 ms in parallel; at 172k
# 3.8 ms against 3.4 ms)
SERIAL_BELOW = 100_000


@ti.data_oriented
class CellGrid:
    def __init__(self, position: ti.Field, n_particles: int, lower, upper, periodic, support: float, reach: int = 2,
                 free_slots: tuple | None = None):
        """``support``: the search radius; cells are at least support / reach wide. ``free_slots``: (count, end),
        a scalar field and a slot index: the slots from count[None] to end hold no particle and are left out
        (Particles: the free fluid slots); None: every slot holds one."""
        self.free_slots, self.has_free_slots = free_slots, free_slots is not None
        dim = len(lower)
        self.reach = reach
        self.dim = dim
        self.position = position
        self.n_particles = n_particles
        self.periodic = tuple(bool(p) for p in periodic)
        self.lower = tuple(float(v) for v in lower)
        self.length = tuple(float(u - l) for l, u in zip(lower, upper))
        counts, widths = [], []
        for k in range(dim):
            n = max(1, int(math.floor(self.length[k] * reach / support)))
            if self.periodic[k] and n < 2 * reach + 1:
                raise ValueError(f"a periodic axis needs at least {2 * reach + 1} cells of support / {reach} (= {2 + 1 / reach:g} search radii)")
            counts.append(n)
            widths.append(self.length[k] / n)
        self.cells = tuple(counts)
        self.inv_width = tuple(1.0 / w for w in widths)
        self.support2 = support * support
        self.n_cells = math.prod(counts)
        self.cell_of = ti.field(ti.i32, n_particles)
        self.cell_count = ti.field(ti.i32, self.n_cells)
        self.cell_start = ti.field(ti.i32, self.n_cells)
        self.cell_cursor = ti.field(ti.i32, self.n_cells)
        self.sorted_index = ti.field(ti.i32, n_particles)
        # a parallel loop costs ~0.1 ms to dispatch and wake the other threads on the CPU backend (see SERIAL_BELOW)
        self.serial = n_particles < SERIAL_BELOW

    @ti.func
    def holds_particle(self, i):
        held = True
        if ti.static(self.has_free_slots):
            held = i < self.free_slots[0][None] or i >= self.free_slots[1]
        return held

    @ti.func
    def cell_coordinates(self, x):
        c = ti.Vector.zero(ti.i32, self.dim)
        for k in ti.static(range(self.dim)):
            ck = ti.cast(ti.floor((x[k] - self.lower[k]) * self.inv_width[k]), ti.i32)
            c[k] = ti.min(ti.max(ck, 0), self.cells[k] - 1)  # outside the box: the edge cell
        return c

    @ti.func
    def linear_index(self, c):
        index = c[self.dim - 1]
        for k in ti.static(range(self.dim - 2, -1, -1)):
            index = index * self.cells[k] + c[k]
        return index

    @ti.kernel
    def _count(self):
        ti.loop_config(serialize=self.serial)
        for c in range(self.n_cells):
            self.cell_count[c] = 0
        ti.loop_config(serialize=self.serial)
        for i in range(self.n_particles):
            if self.holds_particle(i):
                c = self.linear_index(self.cell_coordinates(self.position[i]))
                self.cell_of[i] = c
                ti.atomic_add(self.cell_count[c], 1)

    @ti.kernel
    def _scan_and_fill(self):
        ti.loop_config(serialize=True)
        for c in range(self.n_cells):  # exclusive scan
            start = 0
            if c > 0:
                start = self.cell_start[c - 1] + self.cell_count[c - 1]
            self.cell_start[c] = start
            self.cell_cursor[c] = start
        ti.loop_config(serialize=True)
        for i in range(self.n_particles):
            if self.holds_particle(i):
                c = self.cell_of[i]
                self.sorted_index[self.cell_cursor[c]] = i
                self.cell_cursor[c] += 1

    def build(self):
        self._count()
        self._scan_and_fill()

    @ti.func
    def sum_over_neighbours(self, i, term: ti.template(), acc):
        """acc + sum of term(i, j, r_ij, |r_ij|^2) over all j != i closer than the kernel support."""
        return self._over_cells(i, term, acc, True)

    @ti.func
    def fold_over_candidates(self, i, visit: ti.template(), acc):
        """acc = visit(i, j, r_ij, |r_ij|^2, acc) for every particle j (i itself included) in the cells around
        i's, near or not: the visit does its own test, without a branch if it can (a branch on the distance
        of disordered particles is mispredicted about half the time)."""
        return self._over_cells(i, visit, acc, False)

    @ti.func
    def _over_cells(self, i, term: ti.template(), acc, filtered: ti.template()):
        """The loop of sum_over_neighbours (filtered) and fold_over_candidates.

        Cells are numbered with the first axis fastest, so the three cells of a row along it hold one
        contiguous run of sorted particles: each of the 3^(dim-1) rows is one loop (plus, on a periodic
        first axis, one wrapped cell at the ends).
        """
        xi = self.position[i]
        ci = self.cell_coordinates(xi)
        n0 = self.cells[0]
        reach = ti.static(self.reach)
        for offset in ti.static(ti.grouped(ti.ndrange(*([(-reach, reach + 1)] * (self.dim - 1))))):
            nc = ci
            shift = ti.Vector.zero(self.position.dtype, self.dim)  # periodic image of the neighbour row
            inside = True
            for k in ti.static(range(1, self.dim)):
                nc[k] = ci[k] + offset[k - 1]
                if ti.static(self.periodic[k]):
                    wrapped = (nc[k] + self.cells[k]) % self.cells[k]
                    shift[k] = (wrapped - nc[k]) * (self.length[k] / self.cells[k])
                    nc[k] = wrapped
                elif nc[k] < 0 or nc[k] >= self.cells[k]:
                    inside = False
            if inside:
                x_lo, x_hi = ti.max(ci[0] - reach, 0), ti.min(ci[0] + reach, n0 - 1)
                # the cells wrapped across a periodic first axis
                extra_lo, extra_hi, extra_shift = 0, -1, 0.0
                if ti.static(self.periodic[0]):
                    if ci[0] - reach < 0:
                        extra_lo, extra_hi, extra_shift = ci[0] - reach + n0, n0 - 1, self.length[0]
                    elif ci[0] + reach > n0 - 1:
                        extra_lo, extra_hi, extra_shift = 0, ci[0] + reach - n0, -self.length[0]
                for segment in range(2):
                    lo, hi, sx = x_lo, x_hi, 0.0
                    if segment == 1:
                        lo, hi, sx = extra_lo, extra_hi, extra_shift
                    if lo <= hi:
                        nc[0] = lo
                        first = self.linear_index(nc)
                        last = first + hi - lo
                        row_shift = shift
                        row_shift[0] = sx
                        for s in range(self.cell_start[first], self.cell_start[last] + self.cell_count[last]):
                            j = self.sorted_index[s]
                            r_ij = xi - self.position[j] + row_shift
                            r2 = r_ij.norm_sqr()
                            if ti.static(filtered):
                                if r2 < self.support2 and j != i:
                                    acc += term(i, j, r_ij, r2)
                            else:
                                acc = term(i, j, r_ij, r2, acc)
        return acc

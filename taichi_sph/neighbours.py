"""Verlet neighbour list: each particle's neighbours within the kernel support plus a skin.

The list is filled from the cell grid and kept while no particle can have moved more than half the skin
since (Verlet 1967; Allen & Tildesley, Computer Simulation of Liquids, sec. 5.3): then every pair closer
than the support is still in it. The list holds indices, so only motion relative to the other particles
counts: the solver bounds it by the sum over steps of dt (|v - c|max + dt/2 |a|max), c the centre of the
box of the velocities (Solver._relative_speed_bound), which needs no pass over the particles. With the default skin (5% of the
support) the passes loop over 1.1x the true neighbours instead of the 2.2x that a search of the cells
visits, and one build serves the density and force passes of several steps (about 7 in the dam break's
surge at dx = 0.01 m). The pair sums re-check |r| < support and take the nearest periodic image, so a list that is
still valid gives exactly the neighbour sums of a fresh cell search.

The rows are stored one after another in one pool (compressed sparse rows): row i holds count[i] indices from
start[i] in room[i] slots, laid out from the counts of the previous build with a little room to grow (slack(count)
slots, and a spare one), so one pass over the candidates fills the list. The few rows that outgrew their room
(a lattice shell entering at once) are given new room at the pool's end and filled again, alone; when many did
(the first build), the layout is redone from the new counts and the list filled again. The pool is sized from
what the particles can hold (row_slots): a fluid row the neighbours of the lattice 5% compressed, a wall row the
fluid that fits on its side of the wall. Rows of one fixed length would be 1.4x larger for the fluid and leave
most wall rows empty.
"""


import math
import time

import numpy as np
import taichi as ti

from .grid import CellGrid

FILLS = ("branching", "branch_free")
EXPLORE_EVERY = 32  # builds between trials of the fill not in use
COMPRESSION = 1.05  # the pool's fluid density over the lattice's, at most


SLACK_BASE, SLACK_DIVISOR = 2, 32  # room a row keeps to grow between builds: 2 + count // 32 slots


def slack(count):
    """Room a row keeps to grow between builds beyond its count: the few particles that cross its shell."""
    return SLACK_BASE + count // SLACK_DIVISOR


def row_slots(dim: int, radius: float, volume: float, n_fluid_rows: int, walls=None, fluid_lower=None,
              fluid_upper=None, periodic=None, dp: float = 0.0) -> int:
    """Slots of the pool: each row's expected neighbours within ``radius`` (support + skin) at COMPRESSION times
    the lattice density (one particle per ``volume``), its slack and its spare slot. A fluid row: the full ball.
    A wall row (``walls``: their positions, n x dim) holds fluid only, which stays inside the box ``fluid_lower``
    .. ``fluid_upper`` (to within dp/4, along the non-``periodic`` axes): its ball's cap on the box's side of the
    farthest face it lies beyond, a bound for the ball within the box."""
    def expected(v):
        count = np.ceil(COMPRESSION * v / volume).astype(np.int64)
        return count + slack(count) + 1

    if dim == 2:
        def cap(d):  # circular segment beyond a chord at distance d from the centre
            return radius * radius * np.arccos(d / radius) - d * np.sqrt(radius * radius - d * d)
        ball = math.pi * radius * radius
    else:
        def cap(d):  # spherical cap of height radius - d
            return math.pi / 3.0 * (radius - d) ** 2 * (2.0 * radius + d)
        ball = 4.0 / 3.0 * math.pi * radius ** 3
    total = n_fluid_rows * int(expected(np.asarray(ball)))
    if walls is not None and len(walls):
        walls = np.asarray(walls, dtype=float).reshape(len(walls), dim)
        beyond = np.zeros(len(walls))
        for k in range(dim):
            if not periodic[k]:
                beyond = np.maximum(beyond, np.maximum(fluid_lower[k] - walls[:, k], walls[:, k] - fluid_upper[k]))
        d = np.clip(beyond - 0.25 * dp, 0.0, radius)
        total += int(expected(np.where(beyond > 0.0, cap(d), ball)).sum())
    return total


class NeighbourOverflow(RuntimeError):
    """A particle has more neighbours than the list holds: the particles have clumped."""


@ti.data_oriented
class NeighbourList:
    def __init__(self, position: ti.Field, n_particles: int, lower, upper, periodic, support: float,
                 skin: float, capacity: int, n_fluid: int | None = None, free_slots: tuple | None = None,
                 pool: int | None = None):
        """``capacity``: the most neighbours a row may hold (more: the particles have clumped).
        ``n_fluid``: the particles from n_fluid on are walls, whose rows keep fluid neighbours only (every
        pass over a wall particle sums over fluid particles alone); None: every row keeps every neighbour.
        ``free_slots``: slots that hold no particle (see CellGrid); their rows stay empty.
        ``pool``: slots for all rows together (row_slots); None: room for every row at full capacity."""
        self.dim = len(lower)
        self.n_fluid = n_particles if n_fluid is None else n_fluid
        self.position = position
        self.n_particles = n_particles
        self.periodic = tuple(bool(p) for p in periodic)
        self.length = tuple(float(u - l) for l, u in zip(lower, upper))
        self.support2 = support * support
        self.skin = skin
        self.radius2 = (support + skin) ** 2
        self.capacity = capacity
        self.grid = CellGrid(position, n_particles, lower, upper, periodic, support + skin, free_slots=free_slots)
        self.pool = n_particles * (capacity + slack(capacity) + 1) if pool is None else int(pool)
        self.neighbour = ti.field(ti.i32, self.pool)  # the rows, one after another
        self.start = ti.field(ti.i32, n_particles)  # row i: room[i] slots from start[i] (the last: spare)
        self.room = ti.field(ti.i32, n_particles)
        self.count = ti.field(ti.i32, n_particles)
        self.most = ti.field(ti.i32, ())           # largest neighbour count at the last fill
        self.short = ti.field(ti.i32, ())          # rows that outgrew their room at the last fill
        self.used = ti.field(ti.i32, ())           # slots laid out
        self.most_used = 0                         # the most slots laid out at any build
        self.refills = 0                           # builds that filled the whole list twice
        self.spills = 0                            # builds that filled a few rows again at the pool's end
        self.builds = 0
        self.fill_calls = {name: 0 for name in FILLS}
        self.fill_seconds = {name: None for name in FILLS}  # smoothed time of a fill, from its second call

    @ti.func
    def nearest_image(self, r):
        for k in ti.static(range(self.dim)):
            if ti.static(self.periodic[k]):
                r[k] -= self.length[k] * ti.round(r[k] / self.length[k])
        return r

    # Two equivalent fills: the same rows in the same order. On particles still on their lattice the branch on
    # the distance is predicted and the branching fill is ~2x faster; in a developed flow it is mispredicted
    # about half the time and the branch-free one is ~1.5x faster (measured at 24k particles). build() times
    # them and uses the faster, trying the other every EXPLORE_EVERY builds.
    @ti.func
    def _keep(self, i, j, r2):
        return (r2 < self.radius2) & (j != i) & ((i < self.n_fluid) | (j < self.n_fluid))

    @ti.func
    def _slot(self, i, k):
        """Slot of row i's k-th neighbour; a row past its room writes into its spare last slot."""
        return self.start[i] + ti.min(k, self.room[i] - 1)

    @ti.func
    def _store_branching(self, i, j, r_ij, r2, k):
        if self._keep(i, j, r2):
            self.neighbour[self._slot(i, k)] = j
            k += 1
        return k

    @ti.func
    def _store_branch_free(self, i, j, r_ij, r2, k):
        """Row i holds k neighbours: j goes into slot k, and counts only if it is a neighbour (else the next
        candidate overwrites it; a full row writes into its spare last slot)."""
        self.neighbour[self._slot(i, k)] = j
        return k + ti.select(self._keep(i, j, r2), 1, 0)

    @ti.func
    def _fill_with(self, store: ti.template()):
        for i in range(self.n_particles):
            held = 0
            if self.grid.holds_particle(i):
                held = self.grid.fold_over_candidates(i, store, 0)
            self.count[i] = held
        self.most[None] = 0
        self.short[None] = 0
        ti.loop_config(serialize=True)  # an atomic max from every thread on one value would contend
        for i in range(self.n_particles):
            self.most[None] = ti.max(self.most[None], self.count[i])
            self.short[None] += ti.select(self.count[i] > self.room[i] - 1, 1, 0)

    @ti.func
    def _room_for(self, count, with_slack):
        """Slots a row of ``count`` neighbours is given: count, its slack (with_slack = 1) and a spare slot."""
        return count + with_slack * (SLACK_BASE + count // SLACK_DIVISOR) + 1

    @ti.kernel
    def _lay_out(self, with_slack: ti.i32):
        """start[] and room[] from the last fill's counts (each row count + slack + a spare slot, or count + a
        spare slot); used: the slots they take (the pool must hold them)."""
        self.used[None] = 0
        ti.loop_config(serialize=True)  # a prefix sum
        for i in range(self.n_particles):
            room = self._room_for(self.count[i], with_slack)
            self.start[i] = ti.min(self.used[None], self.pool - 1)
            self.room[i] = ti.max(ti.min(room, self.pool - self.start[i]), 1)  # clipped: the caller raises
            self.used[None] += room

    @ti.kernel
    def _spill(self):
        """Rows that outgrew their room get count + slack + 1 slots at the pool's end, and are filled again."""
        for i in range(self.n_particles):
            if self.count[i] > self.room[i] - 1:
                room = self._room_for(self.count[i], 1)
                base = ti.atomic_add(self.used[None], room)
                if base + room <= self.pool:  # else used > pool: the caller lays the list out afresh
                    self.start[i] = base
                    self.room[i] = room
                    self.count[i] = self.grid.fold_over_candidates(i, self._store_branching, 0)

    @ti.kernel
    def _fill_branching(self):
        self._fill_with(self._store_branching)

    @ti.kernel
    def _fill_branch_free(self):
        self._fill_with(self._store_branch_free)

    def _choose_fill(self) -> str:
        untried = [name for name in FILLS if self.fill_seconds[name] is None]
        if untried:
            return untried[0]
        faster, other = sorted(FILLS, key=self.fill_seconds.get)
        return other if self.builds % EXPLORE_EVERY == 0 else faster

    def build(self, fill: str | None = None):
        """Rebuild the grid and the list; ``fill``: one of FILLS, else the faster of them."""
        self.grid.build()
        fill = fill or self._choose_fill()
        self._lay_out_within_pool()  # from the last build's counts (none before the first: rows of 3 slots)
        start = time.perf_counter()
        getattr(self, f"_fill_{fill}")()
        short = int(self.short[None])  # waits for the kernel
        took, before = time.perf_counter() - start, self.fill_seconds[fill]
        self.fill_calls[fill] += 1
        if self.fill_calls[fill] > 1:  # the first call compiles
            self.fill_seconds[fill] = took if before is None else 0.7 * before + 0.3 * took
        most = int(self.most[None])
        if most > self.capacity:
            raise NeighbourOverflow(
                f"a particle has {most} neighbours within the support plus skin, more than a row may hold "
                f"({self.capacity}): the particles have clumped")
        if short and short * 64 <= self.n_particles:  # a few rows outgrew their room: refill them at the end
            self._spill()
            self.spills += 1
        if (short and int(self.used[None]) > self.pool) or short * 64 > self.n_particles:
            self._lay_out_within_pool()  # from the counts just found
            getattr(self, f"_fill_{fill}")()  # the same candidates: every row now fits
            self.refills += 1
        self.most_used = max(self.most_used, int(self.used[None]))
        self.builds += 1

    def _lay_out_within_pool(self):
        self._lay_out(1)
        if int(self.used[None]) > self.pool:
            self._lay_out(0)  # no room to grow: a row that grows has the layout redone at once
        used = int(self.used[None])
        if used > self.pool:
            raise NeighbourOverflow(
                f"the neighbour rows need {used:,} slots, more than the pool holds ({self.pool:,}: the neighbours "
                f"of the lattice {COMPRESSION - 1:.0%} compressed): the particles have clumped")

    @ti.func
    def sum_over_neighbours(self, i, term: ti.template(), acc):
        """acc + sum of term(i, j, r_ij, |r_ij|^2) over all j != i closer than the kernel support."""
        xi = self.position[i]
        first = self.start[i]
        for k in range(first, first + self.count[i]):  # a build leaves every count within its row's room
            j = self.neighbour[k]
            r_ij = self.nearest_image(xi - self.position[j])
            r2 = r_ij.norm_sqr()
            if r2 < self.support2:
                acc += term(i, j, r_ij, r2)
        return acc

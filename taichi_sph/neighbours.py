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
"""


import time

import taichi as ti

from .grid import CellGrid

FILLS = ("branching", "branch_free")
EXPLORE_EVERY = 32  # builds between trials of the fill not in use


class NeighbourOverflow(RuntimeError):
    """A particle has more neighbours than the list holds: the particles have clumped."""


@ti.data_oriented
class NeighbourList:
    def __init__(self, position: ti.Field, n_particles: int, lower, upper, periodic, support: float,
                 skin: float, capacity: int, n_fluid: int | None = None, free_slots: tuple | None = None):
        """``n_fluid``: the particles from n_fluid on are walls, whose rows keep fluid neighbours only (every
        pass over a wall particle sums over fluid particles alone); None: every row keeps every neighbour.
        ``free_slots``: slots that hold no particle (see CellGrid); their rows stay empty."""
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
        self.neighbour = ti.field(ti.i32, (n_particles, capacity + 1))  # the last column: see _store
        self.count = ti.field(ti.i32, n_particles)
        self.most = ti.field(ti.i32, ())           # largest neighbour count at the last build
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
    def _store_branching(self, i, j, r_ij, r2, k):
        if self._keep(i, j, r2):
            self.neighbour[i, ti.min(k, self.capacity)] = j
            k += 1
        return k

    @ti.func
    def _store_branch_free(self, i, j, r_ij, r2, k):
        """Row i holds k neighbours: j goes into slot k, and counts only if it is a neighbour (else the next
        candidate overwrites it; a full row writes into the spare last column)."""
        self.neighbour[i, ti.min(k, self.capacity)] = j
        return k + ti.select(self._keep(i, j, r2), 1, 0)

    @ti.func
    def _fill_with(self, store: ti.template()):
        for i in range(self.n_particles):
            held = 0
            if self.grid.holds_particle(i):
                held = self.grid.fold_over_candidates(i, store, 0)
            self.count[i] = held
        self.most[None] = 0
        ti.loop_config(serialize=True)  # an atomic max from every thread on one value would contend
        for i in range(self.n_particles):
            self.most[None] = ti.max(self.most[None], self.count[i])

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
        start = time.perf_counter()
        getattr(self, f"_fill_{fill}")()
        most = int(self.most[None])  # waits for the kernel
        took, before = time.perf_counter() - start, self.fill_seconds[fill]
        self.fill_calls[fill] += 1
        if self.fill_calls[fill] > 1:  # the first call compiles
            self.fill_seconds[fill] = took if before is None else 0.7 * before + 0.3 * took
        self.builds += 1
        if most > self.capacity:
            raise NeighbourOverflow(
                f"a particle has {most} neighbours within the support plus skin, more than the list holds "
                f"({self.capacity}): the particles have clumped")

    @ti.func
    def sum_over_neighbours(self, i, term: ti.template(), acc):
        """acc + sum of term(i, j, r_ij, |r_ij|^2) over all j != i closer than the kernel support."""
        xi = self.position[i]
        for k in range(ti.min(self.count[i], self.capacity)):
            j = self.neighbour[i, k]
            r_ij = self.nearest_image(xi - self.position[j])
            r2 = r_ij.norm_sqr()
            if r2 < self.support2:
                acc += term(i, j, r_ij, r2)
        return acc

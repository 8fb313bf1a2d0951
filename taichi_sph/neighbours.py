"""Verlet neighbour list: each particle's neighbours within the kernel support plus a skin.

The list is filled from the cell grid and kept while no particle can have moved more than half the skin
since (Verlet 1967; Allen & Tildesley, Computer Simulation of Liquids, sec. 5.3): then every pair closer
than the support is still in it. The solver bounds the distance moved by the sum over steps of
dt (|v|max + dt/2 |a|max), which needs no pass over the particles. With the default skin (5% of the
support) the passes loop over 1.1x the true neighbours instead of the 2.2x that a search of the cells
visits, and one build serves the density and force passes of several steps (every 2-3 steps in the dam
break's surge). The pair sums re-check |r| < support and take the nearest periodic image, so a list that is
still valid gives exactly the neighbour sums of a fresh cell search.
"""


import taichi as ti

from .grid import CellGrid


class NeighbourOverflow(RuntimeError):
    """A particle has more neighbours than the list holds: the particles have clumped."""


@ti.data_oriented
class NeighbourList:
    def __init__(self, position: ti.Field, n_particles: int, lower, upper, periodic, support: float,
                 skin: float, capacity: int):
        self.dim = len(lower)
        self.position = position
        self.n_particles = n_particles
        self.periodic = tuple(bool(p) for p in periodic)
        self.length = tuple(float(u - l) for l, u in zip(lower, upper))
        self.support2 = support * support
        self.skin = skin
        self.radius2 = (support + skin) ** 2
        self.capacity = capacity
        self.grid = CellGrid(position, n_particles, lower, upper, periodic, support + skin)
        self.neighbour = ti.field(ti.i32, (n_particles, capacity))
        self.count = ti.field(ti.i32, n_particles)
        self.most = ti.field(ti.i32, ())           # largest neighbour count at the last build
        self.builds = 0

    @ti.func
    def nearest_image(self, r):
        for k in ti.static(range(self.dim)):
            if ti.static(self.periodic[k]):
                r[k] -= self.length[k] * ti.round(r[k] / self.length[k])
        return r

    @ti.func
    def _store(self, i, j, r_ij, r2):
        out = 0
        if r2 < self.radius2:
            k = self.count[i]
            if k < self.capacity:
                self.neighbour[i, k] = j
            self.count[i] = k + 1
            out = 1
        return out

    @ti.kernel
    def _fill(self):
        for i in range(self.n_particles):
            self.count[i] = 0
            self.grid.sum_over_neighbours(i, self._store, 0)
        self.most[None] = 0
        ti.loop_config(serialize=True)  # an atomic max from every thread on one value would contend
        for i in range(self.n_particles):
            self.most[None] = ti.max(self.most[None], self.count[i])

    def build(self):
        self.grid.build()
        self._fill()
        self.builds += 1
        most = int(self.most[None])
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

"""The cell grid finds exactly the brute-force neighbours, across periodic boundaries too."""
import numpy as np
import pytest
import taichi as ti

from taichi_sph.grid import CellGrid


@ti.data_oriented
class _Probe:
    def __init__(self, grid, n):
        self.grid = grid
        self.count = ti.field(ti.i32, n)
        self.checksum = ti.field(ti.f64, n)  # sum of j * |r_ij|^2 identifies the neighbour set

    @ti.func
    def _term(self, i, j, r_ij, r2):
        return ti.Vector([1.0, ti.cast(j, ti.f64) * r2])

    @ti.kernel
    def run(self):
        for i in range(self.grid.n_particles):
            s = self.grid.sum_over_neighbours(i, self._term, ti.Vector([0.0, 0.0]))
            self.count[i] = ti.cast(s[0], ti.i32)
            self.checksum[i] = s[1]


def brute_force(x, lower, upper, periodic, support):
    d = x[:, None, :] - x[None, :, :]
    for k, p in enumerate(periodic):
        if p:
            L = upper[k] - lower[k]
            d[..., k] -= L * np.round(d[..., k] / L)
    r2 = (d ** 2).sum(-1)
    near = (r2 < support ** 2) & ~np.eye(len(x), dtype=bool)
    return near.sum(1), (near * r2 * np.arange(len(x))[None, :]).sum(1)


def assert_probe_matches_brute_force(search, x, lower, upper, periodic, support):
    probe = _Probe(search, len(x))
    probe.run()
    count, checksum = brute_force(x, lower, upper, periodic, support)
    assert count.mean() > 10
    np.testing.assert_array_equal(probe.count.to_numpy(), count)
    np.testing.assert_allclose(probe.checksum.to_numpy(), checksum, rtol=1e-12, atol=1e-12)


BOXES = {2: ((0.0, 0.0), (1.0, 0.6), 0.13, 700), 3: ((0.0, 0.0, 0.0), (0.7, 0.5, 0.6), 0.16, 900)}


@pytest.mark.parametrize("periodic", [(False, False), (True, False), (True, True),
                                      (False, False, False), (True, True, False), (True, False, True)])
def test_neighbours_match_brute_force(periodic):
    """In 2D and 3D (the 5^dim cells around a particle's, rows along x, wrapped images along any periodic axis)."""
    dim = len(periodic)
    lower, upper, support, n = BOXES[dim]
    rng = np.random.default_rng(dim - 1)
    x = rng.uniform(lower, upper, size=(n, dim))
    if not periodic[-1]:  # some particles outside the box along a closed axis: clamped into edge cells
        x[:20, -1] = rng.uniform(upper[-1], upper[-1] + 0.2, 20)
    pos = ti.Vector.field(dim, ti.f64, len(x))
    pos.from_numpy(x)
    grid = CellGrid(pos, len(x), lower, upper, periodic, support)
    grid.build()
    assert_probe_matches_brute_force(grid, x, lower, upper, periodic, support)
    if periodic[0]:  # the wrap really is exercised
        left, right = x[:, 0] < support, x[:, 0] > upper[0] - support
        assert left.any() and right.any()


def test_grid_rejects_too_short_periodic_axis():
    pos = ti.Vector.field(2, ti.f64, 4)
    with pytest.raises(ValueError):
        CellGrid(pos, 4, (0.0, 0.0), (0.24, 1.0), (True, False), 0.1)


@pytest.mark.parametrize("periodic", [(False, False), (True, True), (True, True, False)])
def test_neighbour_list_matches_brute_force_after_moving_within_the_skin(periodic):
    """A list built at one set of positions gives the brute-force neighbours at positions moved < skin / 2
    (in 3D too, across two periodic axes)."""
    from taichi_sph.neighbours import NeighbourList

    dim = len(periodic)
    rng = np.random.default_rng(2)
    lower, upper, support, n = BOXES[dim]
    skin = 0.02
    x = rng.uniform(lower, upper, size=(n, dim))
    pos = ti.Vector.field(dim, ti.f64, len(x))
    pos.from_numpy(x)
    neighbours = NeighbourList(pos, len(x), lower, upper, periodic, support, skin, 128 if dim == 2 else 256)
    neighbours.build()
    step = rng.normal(size=x.shape)
    step *= (0.49 * skin / np.linalg.norm(step, axis=1))[:, None]
    moved = x + step
    for k, p in enumerate(periodic):  # wrapped back into the box, as the integrator does
        if p:
            moved[:, k] = lower[k] + np.mod(moved[:, k] - lower[k], upper[k] - lower[k])
    pos.from_numpy(moved)
    assert_probe_matches_brute_force(neighbours, moved, lower, upper, periodic, support)


def test_neighbour_list_reports_overflow():
    from taichi_sph.neighbours import NeighbourList, NeighbourOverflow

    x = np.random.default_rng(3).uniform(0.0, 0.05, size=(40, 2))  # 40 particles inside one support
    pos = ti.Vector.field(2, ti.f64, len(x))
    pos.from_numpy(x)
    neighbours = NeighbourList(pos, len(x), (0.0, 0.0), (1.0, 1.0), (False, False), 0.13, 0.01, 16)
    with pytest.raises(NeighbourOverflow, match="39 neighbours"):
        neighbours.build()


def _ordered_rows(neighbours, n):
    count, start, pool = neighbours.count.to_numpy(), neighbours.start.to_numpy(), neighbours.neighbour.to_numpy()
    return [pool[start[i]:start[i] + count[i]].tolist() for i in range(n)]


def _rows(neighbours, n):
    return [set(row) for row in _ordered_rows(neighbours, n)]


def test_wall_rows_hold_fluid_neighbours_only():
    """Particles from n_fluid on are walls: their rows keep the fluid neighbours within support + skin, the fluid
    rows keep every neighbour (walls included)."""
    from taichi_sph.neighbours import NeighbourList

    rng = np.random.default_rng(4)
    lower, upper, support, skin, n_fluid = (0.0, 0.0), (1.0, 0.6), 0.13, 0.02, 500
    x = rng.uniform(lower, upper, size=(700, 2))
    pos = ti.Vector.field(2, ti.f64, len(x))
    pos.from_numpy(x)
    neighbours = NeighbourList(pos, len(x), lower, upper, (False, False), support, skin, 128, n_fluid=n_fluid)
    neighbours.build()
    r2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(-1)
    near = (r2 < (support + skin) ** 2) & ~np.eye(len(x), dtype=bool)
    rows = _rows(neighbours, len(x))
    for i in range(len(x)):
        expected = set(np.flatnonzero(near[i] & (np.arange(len(x)) < n_fluid if i >= n_fluid else True)).tolist())
        assert rows[i] == expected
    assert any(j >= n_fluid for i in range(n_fluid) for j in rows[i])  # fluid rows do hold walls


def test_a_row_filled_to_capacity_keeps_every_neighbour():
    """The list writes every candidate into the next free slot and counts only the neighbours: a row holding
    exactly `capacity` neighbours must not lose its last one to the candidates after it."""
    from taichi_sph.neighbours import NeighbourList

    rng = np.random.default_rng(5)
    x = rng.uniform(0.0, 1.0, size=(400, 2))
    pos = ti.Vector.field(2, ti.f64, len(x))
    pos.from_numpy(x)
    support, skin = 0.13, 0.01
    r2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(-1)
    near = (r2 < (support + skin) ** 2) & ~np.eye(len(x), dtype=bool)
    capacity = int(near.sum(1).max())  # the fullest row is exactly full
    neighbours = NeighbourList(pos, len(x), (0.0, 0.0), (1.0, 1.0), (False, False), support, skin, capacity)
    neighbours.build()
    rows = _rows(neighbours, len(x))
    full = [i for i in range(len(x)) if near[i].sum() == capacity]
    assert full
    for i in range(len(x)):
        assert rows[i] == set(np.flatnonzero(near[i]).tolist())


def test_both_fills_build_the_same_rows_and_the_faster_is_used():
    from taichi_sph import neighbours as nl

    rng = np.random.default_rng(7)
    x = rng.uniform(0.0, 1.0, size=(600, 2))
    pos = ti.Vector.field(2, ti.f64, len(x))
    pos.from_numpy(x)
    lists = nl.NeighbourList(pos, len(x), (0.0, 0.0), (1.0, 1.0), (True, False), 0.13, 0.01, 128, n_fluid=450)
    rows = {}
    for fill in nl.FILLS:
        lists.build(fill)
        rows[fill] = _ordered_rows(lists, len(x))  # in order
    assert rows["branching"] == rows["branch_free"] and sum(map(len, rows["branching"])) > 10 * len(x)
    # each fill is tried twice (its first call compiles), then the faster one is used, the other every
    # EXPLORE_EVERY builds
    fresh = nl.NeighbourList(pos, len(x), (0.0, 0.0), (1.0, 1.0), (True, False), 0.13, 0.01, 128)
    used = []
    for _ in range(4):
        used.append(fresh._choose_fill())
        fresh.build(used[-1])
    assert sorted(used) == sorted(2 * list(nl.FILLS))
    fresh.fill_seconds = {"branching": 2e-3, "branch_free": 1e-3}
    fresh.builds = 5
    assert fresh._choose_fill() == "branch_free"
    fresh.builds = nl.EXPLORE_EVERY
    assert fresh._choose_fill() == "branching"


def _brute_force_rows(x, n_fluid, support):
    """Neighbour count and checksum of every particle, wall rows over fluid particles only (as the list keeps)."""
    r2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(-1)
    near = (r2 < support ** 2) & ~np.eye(len(x), dtype=bool)
    near[n_fluid:, n_fluid:] = False
    return near.sum(1), (near * r2 * np.arange(len(x))[None, :]).sum(1)


def test_a_translating_list_stays_exact_past_the_skin():
    """The list holds indices: a common translation of every particle, however far, leaves it valid; only motion
    relative to the others (here 0.49 x skin / 2 each) counts."""
    from taichi_sph.neighbours import NeighbourList

    rng = np.random.default_rng(8)
    lower, upper, support, skin = (0.0, 0.0), (1.0, 0.6), 0.13, 0.02
    x = rng.uniform(lower, upper, size=(700, 2))
    pos = ti.Vector.field(2, ti.f64, len(x))
    pos.from_numpy(x)
    neighbours = NeighbourList(pos, len(x), lower, upper, (True, True), support, skin, 128)
    neighbours.build()
    step = rng.normal(size=x.shape)
    step *= (0.49 * skin / np.linalg.norm(step, axis=1))[:, None]
    moved = x + step + np.array([0.37, -0.21])  # the shift: 18 and 10 skins
    moved = np.array(lower) + np.mod(moved - np.array(lower), np.array(upper) - np.array(lower))
    pos.from_numpy(moved)
    assert_probe_matches_brute_force(neighbours, moved, lower, upper, (True, True), support)


@pytest.mark.parametrize("surge", [False, True])
def test_the_kept_list_holds_every_neighbour_at_every_step(surge):
    """The solver keeps the list while no particle can have moved half the skin relative to the others: at every
    step of the dam break (from rest, and with the whole column given 6.3 m/s, as the benchmark does) every
    particle's neighbour sum over the kept list equals the brute-force one, with far fewer builds than steps."""
    import math

    from helpers import CASES
    from taichi_sph.assemble import build_solver
    from taichi_sph.config import load

    # c0 = 200 m/s as the list policy was measured with (the shipped 400 m/s halves the steps' motion)
    config = load(CASES / "dam_break.toml", {"particles.spacing": 0.05, "fluid.sound_speed": 200.0})
    _, _, solver = build_solver(config)
    if surge:
        v = solver.velocity.to_numpy()
        v[: solver.n_fluid, 0] = math.sqrt(2.0 * 9.81 * 2.0)
        solver.velocity.from_numpy(v)
    solver.compute_forces()
    r = solver.reductions()
    probe = _Probe(solver.neighbours, solver.n)
    steps = 240  # from rest at c0 = 200 m/s the first rebuild comes after about 150 steps
    for _ in range(steps):
        dt = solver.stable_dt(config.time.cfl, config.time.force_cfl, config.time.viscous_cfl, r)
        solver.step(dt)
        r = solver.reductions()
        probe.run()
        count, checksum = _brute_force_rows(solver.position.to_numpy(), solver.n_fluid, solver.spec.support)
        np.testing.assert_array_equal(probe.count.to_numpy(), count)
        np.testing.assert_allclose(probe.checksum.to_numpy(), checksum, rtol=1e-12, atol=1e-12)
    assert 2 <= solver.neighbours.builds < steps // 2


RANDOM_SUPPORT, RANDOM_SKIN = 0.13, 0.01


def _built_random_list(seed: int, n: int, side: float):
    """n particles uniform in a square of ``side`` (a margin of 0.1 around it), their list built once."""
    from taichi_sph.neighbours import NeighbourList

    x = np.random.default_rng(seed).uniform(0.0, side, size=(n, 2))
    pos = ti.Vector.field(2, ti.f64, len(x))
    pos.from_numpy(x)
    neighbours = NeighbourList(pos, len(x), (-0.1, -0.1), (side + 0.1, side + 0.1), (False, False), RANDOM_SUPPORT,
                               RANDOM_SKIN, 128)
    neighbours.build()
    return x, pos, neighbours


def _assert_rows_apart_within_the_pool(neighbours):
    start, room = neighbours.start.to_numpy(), neighbours.room.to_numpy()
    order = np.argsort(start)
    assert np.all(start[order][:-1] + room[order][:-1] <= start[order][1:])
    assert start[order][-1] + room[order][-1] <= neighbours.pool


def test_rows_that_outgrow_their_room_are_laid_out_again():
    """Rows keep a little room to grow (neighbours.slack); when the particles crowd together between builds
    (here the cloud shrinks by 20%, so rows gain far more than that room) the layout is redone and every row is
    still exact."""
    from taichi_sph.neighbours import slack

    x, pos, neighbours = _built_random_list(11, 500, 1.0)
    before = neighbours.count.to_numpy()
    moved = 0.5 + 0.8 * (x - 0.5)
    pos.from_numpy(moved)
    neighbours.build()
    after = neighbours.count.to_numpy()
    assert np.sum(after > before + slack(before)) > 100  # most rows outgrew their room
    r2 = ((moved[:, None, :] - moved[None, :, :]) ** 2).sum(-1)
    near = (r2 < (RANDOM_SUPPORT + RANDOM_SKIN) ** 2) & ~np.eye(len(x), dtype=bool)
    assert _rows(neighbours, len(x)) == [set(np.flatnonzero(near[i]).tolist()) for i in range(len(x))]
    assert np.all(neighbours.room.to_numpy() >= after + 1)
    _assert_rows_apart_within_the_pool(neighbours)


def test_a_few_rows_that_outgrow_their_room_are_filled_again_alone():
    """When only a few rows outgrow their room (a particle that moved into a crowd), they get new room at the
    pool's end and only they are filled again; every row is still exact, and none overlaps another."""
    x, pos, neighbours = _built_random_list(13, 6000, 3.0)
    moved = x.copy()
    moved[:6] = moved[6] + np.random.default_rng(14).normal(scale=0.01, size=(6, 2))  # six join a seventh
    pos.from_numpy(moved)
    neighbours.build()
    assert neighbours.spills == 1 and neighbours.refills == 1  # the first build's refill only
    rows = _rows(neighbours, len(x))
    for chunk in np.array_split(np.arange(len(x)), 12):
        r2 = ((moved[chunk, None, :] - moved[None, :, :]) ** 2).sum(-1)
        near = (r2 < (RANDOM_SUPPORT + RANDOM_SKIN) ** 2) & (chunk[:, None] != np.arange(len(x))[None, :])
        assert [rows[i] for i in chunk] == [set(np.flatnonzero(row).tolist()) for row in near]
    _assert_rows_apart_within_the_pool(neighbours)


def test_a_pool_too_small_for_the_rows_reports_overflow():
    from taichi_sph.neighbours import NeighbourList, NeighbourOverflow

    x = np.random.default_rng(12).uniform(0.0, 1.0, size=(300, 2))
    pos = ti.Vector.field(2, ti.f64, len(x))
    pos.from_numpy(x)
    neighbours = NeighbourList(pos, len(x), (0.0, 0.0), (1.0, 1.0), (False, False), 0.13, 0.01, 128, pool=3 * 300 + 50)
    with pytest.raises(NeighbourOverflow, match="slots, more than the pool holds"):
        neighbours.build()


@pytest.mark.parametrize("dim", [2, 3])
def test_the_pool_bounds_the_rows_of_a_lattice_in_a_walled_box(dim):
    """row_slots against a uniform lattice filling a box, with wall layers on its non-periodic faces: the
    fluid rows and the walls' fluid rows fit with room to spare (the pool is sized for 5% compression), and the
    pool is not more than a third larger than they need."""
    from taichi_sph.neighbours import NeighbourList, row_slots

    dp, layers, support, skin = 0.1, 3, 0.27, 0.0135
    n = (10, 8, 8) if dim == 3 else (14, 10)
    periodic = (False, True, False) if dim == 3 else (False, False)
    axes = [np.arange(-layers if not p else 0, k + (layers if not p else 0)) for k, p in zip(n, periodic)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, dim)
    inside = np.all([(grid[:, k] >= 0) & (grid[:, k] < n[k]) for k in range(dim)], axis=0)
    x = (np.concatenate([grid[inside], grid[~inside]]) + 0.5) * dp
    n_fluid = int(inside.sum())
    upper = tuple(k * dp for k in n)
    lower = tuple(-layers * dp if not p else 0.0 for p in periodic)
    top = tuple(u + layers * dp if not p else u for u, p in zip(upper, periodic))
    pool = row_slots(dim, support + skin, dp ** dim, n_fluid, x[n_fluid:], (0.0,) * dim, upper, periodic, dp)
    pos = ti.Vector.field(dim, ti.f64, len(x))
    pos.from_numpy(x)
    neighbours = NeighbourList(pos, len(x), lower, top, periodic, support, skin, 200, n_fluid=n_fluid, pool=pool)
    neighbours.build()
    needed = int(neighbours.used[None])
    assert needed <= pool < 1.34 * needed

"""Open boundaries (taichi_sph/boundaries.py): inflow and outflow buffers, a particle count that changes, the
mass balance, the capacity, restart, and the case-file checks.

What each check tests:
- the discharge: particles created over a run against q t / (dx dz) at two depths and speeds; it would catch a
  buffer whose successors were placed at the wrong distance or that lost rows;
- no spurious waves: a uniform stream set up with the buffers' own depth and speed stays uniform next to both
  buffers (depth and depth-averaged velocity within 3% of the set values; a wave sent by a buffer, or a buffer
  that delivered at the wrong speed, breaks it), and the outflow then removes what the inflow delivers;
- the mass balance: the fluid counted in each saved frame against the start + created - removed of the
  diagnostics (a slot mix-up in the exchange, a particle lost or doubled, breaks it);
- restart with a changing count continues the uninterrupted run to round-off.
"""
import h5py
import numpy as np
import pytest

from helpers import DATA, frames, run_case
from taichi_sph.cli import main
from taichi_sph.config import ConfigError, load

BUFFERS = DATA / "buffers.toml"


@pytest.mark.parametrize("depth,speed", [(0.03, 0.5), (0.021, 0.8)])
def test_uniform_stream_between_buffers(tmp_path, depth, speed):
    q = depth * speed
    summary, h5 = run_case(BUFFERS, tmp_path, {"inflow.depth": depth, "inflow.discharge": q,
                                               "outflow.tailwater_depth": depth, "fluid_blocks[0].upper": [0.3, depth],
                                               "fluid_blocks[0].velocity": [speed, 0.0]})
    assert summary.end_time == pytest.approx(0.3)
    with h5py.File(h5) as f:
        mass, rho0 = f.attrs["mass"], 1000.0
        d = {k: f["diagnostics"][k][:] for k in f["diagnostics"]}
        t = d["time"]
    run = frames(h5)
    dp = 0.003
    # the inflow delivers q: created mass / (rho0 t) over the run, within two particles a row
    created = d["created_mass"][-1] / (rho0 * t[-1])
    rows = max(2, round(depth / dp))
    assert created == pytest.approx(q, abs=2 * rows * mass / (rho0 * t[-1]))
    # and the outflow takes it away: the removed rate over the second half within 5% of q
    half = t >= 0.5 * t[-1]
    removed = (d["removed_mass"][half][-1] - d["removed_mass"][half][0]) / (rho0 * (t[half][-1] - t[half][0]))
    assert removed == pytest.approx(q, rel=0.05)
    # the stream stays uniform next to both buffers: depth (fluid volume per length, along_channel) and
    # depth-averaged velocity in a window of 0.03 m a spacing in from each face (measured: within 1.1%)
    from taichi_sph.analysis.along_channel import instantaneous
    for _, state in run[1:]:
        for lower in (dp, 0.3 - dp - 0.03):
            c = instantaneous(state, mass=mass, lower=lower, upper=lower + 0.03, width=0.03, dp=dp, periodic=False,
                              g_normal=9.81)
            assert c["depth"][0] == pytest.approx(depth, rel=0.03)
            assert c["velocity"][0] == pytest.approx(speed, rel=0.03)


def test_mass_balance_is_exact_and_buffers_follow_their_prescription(tmp_path):
    _, h5 = run_case(BUFFERS, tmp_path, {"time.end": 0.15})
    with h5py.File(h5) as f:
        mass = f.attrs["mass"]
        d = {k: f["diagnostics"][k][:] for k in f["diagnostics"]}
        frame_steps = [int(f["frames"][n].attrs["step"]) for n in sorted(f["frames"])]
    run = frames(h5)
    start = np.count_nonzero(run[0][1]["kind"] == 0)
    for (_, state), step in zip(run[1:], frame_steps[1:]):
        k = int(np.searchsorted(d["step"], step))
        counted = np.count_nonzero(state["kind"] == 0)
        assert counted == start + round(d["created_mass"][k] / mass) - round(d["removed_mass"][k] / mass)
        assert counted * mass == pytest.approx(d["stored_mass"][k], rel=1e-12)
        assert len(state["kind"]) - np.count_nonzero(state["kind"] == 1) == d["particle_count"][k]
    assert d["created_mass"][-1] > 0 and d["removed_mass"][-1] > 0
    last = run[-1][1]
    inflow = last["kind"] == 2
    assert np.all(last["position"][inflow, 0] < 0.0 + 1e-3)  # behind the inflow face (within a list skin)
    np.testing.assert_allclose(last["velocity"][inflow, 0], 0.5, rtol=1e-12)  # the prescribed (uniform) profile
    np.testing.assert_allclose(last["velocity"][inflow, 1], 0.0, atol=1e-15)
    assert np.all(last["position"][last["kind"] == 3, 0] >= 0.3)  # the outflow buffer lies past its face


def test_restart_with_a_changing_count_continues_the_run(tmp_path):
    full, part = tmp_path / "full", tmp_path / "part"
    case = str(BUFFERS)
    assert main([case, "--out", str(full), "--t-end", "0.1", "--quiet"]) == 0
    assert main([case, "--out", str(part), "--t-end", "0.05", "--quiet"]) == 0
    assert main([case, "--restart", str(part / "run.h5"), "--t-end", "0.1", "--quiet"]) == 0
    a, b = frames(full / "run.h5"), frames(part / "run.h5")
    assert len(a[-1][1]["kind"]) != len(a[0][1]["kind"])  # the count did change
    np.testing.assert_array_equal(a[-1][1]["kind"], b[-1][1]["kind"])
    for key in ("position", "velocity", "density"):
        np.testing.assert_allclose(b[-1][1][key], a[-1][1][key], rtol=1e-10, atol=1e-12)
    with h5py.File(full / "run.h5") as fa, h5py.File(part / "run.h5") as fb:
        for name in ("created_mass", "removed_mass", "stored_mass"):
            np.testing.assert_allclose(fb[f"diagnostics/{name}"][:], fa[f"diagnostics/{name}"][:], rtol=1e-12)


def test_capacity_running_out_stops_with_one_line(tmp_path, capsys):
    from taichi_sph.assemble import prepare
    with pytest.raises(ConfigError, match="particles.capacity"):
        prepare(load(BUFFERS, {"particles.capacity": 10}))
    # a closed end instead of the outflow and a stream with a free front: a capacity three above the start runs out
    case = tmp_path / "tight.toml"
    text = (BUFFERS.read_text()
            .replace('control = "tailwater"\ntailwater_depth = 0.03', 'control = "none"')
            .replace('z_min = "free_slip"', 'z_min = "free_slip"\nx_max = "free_slip"')
            .replace("upper = [0.3, 0.03]", "upper = [0.15, 0.03]"))  # a free front, far from the wall
    case.write_text(text)
    capacity = prepare(load(case))[1].n_moving + 3
    case.write_text(text.replace("spacing = 0.003", f"spacing = 0.003\ncapacity = {capacity}"))
    out = tmp_path / "run"
    code = main([str(case), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code != 0 and "Traceback" not in err
    line = [l for l in err.splitlines() if "particles.capacity" in l]
    assert len(line) == 1 and f"{capacity:,} fluid slots" in line[0]
    with h5py.File(out / "run.h5") as f:
        assert f["diagnostic_frame"].attrs["reason"] == "capacity"


@pytest.mark.parametrize("edit,key", [
    ({"domain.periodic": ["x"]}, "inflow.enabled"),
    ({"walls.x_min": "no_slip"}, "inflow.enabled"),
    ({"walls.x_max": "free_slip"}, "outflow.control"),
    ({"inflow.discharge": None}, "inflow.discharge"),
    ({"inflow.depth": 0.2}, "inflow.depth"),
    ({"outflow.control": "free_outfall"}, "outflow.tailwater_depth"),
    ({"fluid.hydrostatic_split": True, "outflow.tailwater_depth": 0.04}, "outflow.tailwater_depth"),
    ({"fluid.hydrostatic_split": True, "inflow.depth": 0.02}, "inflow.depth"),
    ({"fluid.hydrostatic_split": True, "outflow.control": "free_outfall", "outflow.tailwater_depth": None},
     "fluid.hydrostatic_split"),
    ({"fluid.hydrostatic_level": 0.02}, "fluid.hydrostatic_level"),
    ({"fluid.hydrostatic_split": True, "fluid.hydrostatic_level": 0.04}, "fluid.hydrostatic_level"),
    ({"fluid.hydrostatic_split": True, "fluid.hydrostatic_level": 0.025, "inflow.depth": 0.02}, "inflow.depth"),
    ({"inflow.profile": "table"}, "inflow.table"),
    ({"inflow.profile": "table", "inflow.table": "missing.csv"}, "inflow.table"),
    ({"inflow.enabled": False}, "inflow.enabled"),
    ({"inflow.enabled": False, "outflow.control": "none", "walls.x_min": "no_slip", "walls.x_max": "no_slip",
      "fluid.initial_profile": "inflow"}, "fluid.initial_profile"),
])
def test_inconsistent_open_boundaries_name_the_key(edit, key):
    text = BUFFERS.read_text()
    for name in [k for k, v in edit.items() if v is None]:  # None: the key left out of the case file
        line = next(l for l in text.splitlines(keepends=True) if l.startswith(name.split(".")[1] + " = "))
        text = text.replace(line, "")
        edit = {k: v for k, v in edit.items() if k != name}
    with pytest.raises(ConfigError) as err:
        from taichi_sph.config import parse
        parse(text, BUFFERS, edit)
    assert f": {key}:" in str(err.value)


def test_a_split_level_below_the_water_frees_the_ends_depths():
    """With fluid.hydrostatic_level below both ends' depths, a tailwater a third above the water's top is a case
    (the default level, the water's top, keeps them within 10% of it), and the split is assembled at that level."""
    from taichi_sph.assemble import physics_spec
    from taichi_sph.config import parse
    from taichi_sph.parameters import derive
    edit = {"fluid.hydrostatic_split": True, "outflow.tailwater_depth": 0.04}
    with pytest.raises(ConfigError):
        parse(BUFFERS.read_text(), BUFFERS, edit)
    config = parse(BUFFERS.read_text(), BUFFERS, dict(edit, **{"fluid.hydrostatic_level": 0.02}))
    assert config.split_level == 0.02
    assert physics_spec(config, derive(config)).hydrostatic_split.surface == pytest.approx(0.02)


def test_table_profile_is_read_and_scaled_to_the_discharge(tmp_path):
    from taichi_sph.assemble import prepare
    table = tmp_path / "profile.csv"
    table.write_text("z,u\n0.0,0.0\n0.03,1.0\n")  # linear: u = z / 0.03 before scaling
    case = tmp_path / "table.toml"
    case.write_text(BUFFERS.read_text().replace('depth = 0.03\n[outflow]', f'depth = 0.03\nprofile = "table"\ntable = "{table.name}"\n[outflow]'))
    _, scene, *_ = prepare(load(case))
    layout = scene.inflow
    assert layout.discharge == pytest.approx(0.015, rel=1e-12)
    np.testing.assert_allclose(layout.u / layout.u[-1], layout.z / layout.z[-1], rtol=1e-12)  # the table's shape
    bad = tmp_path / "bad.csv"
    bad.write_text("z,u\n0.0,0.0\n0.01,x\n")
    with pytest.raises(ConfigError, match="bad.csv line 3"):
        load(tmp_path / "table.toml", {"inflow.table": bad.name})


def test_water_can_start_with_the_inflows_column(tmp_path):
    """fluid.initial_profile = "inflow": every fluid particle starts with the buffer's u at its height, so each
    column of the starting water carries the inflow's discharge (within the lattice's half row at the top)."""
    from taichi_sph.analysis.along_channel import instantaneous
    from taichi_sph.assemble import prepare
    from taichi_sph.boundaries import FLUID

    table = tmp_path / "profile.csv"
    table.write_text("z,u\n0.0,0.0\n0.03,1.0\n")
    case = tmp_path / "table.toml"
    case.write_text(BUFFERS.read_text().replace('depth = 0.03\n[outflow]', f'depth = 0.03\nprofile = "table"\ntable = "{table.name}"\n[outflow]'))
    config = load(case, {"fluid.initial_profile": "inflow"})
    _, scene, *_ = prepare(config)
    fluid = scene.kind == FLUID
    z, u = scene.position[fluid, 1], scene.velocity[fluid, 0]
    np.testing.assert_allclose(u, np.interp(z, scene.inflow.z, scene.inflow.u), rtol=1e-12)
    frame = {"position": scene.position[fluid], "velocity": scene.velocity[fluid], "density": scene.density[fluid]}
    columns = instantaneous(frame, mass=scene.mass, lower=0.0, upper=config.domain.upper[0], width=0.05,
                            dp=config.particles.spacing, periodic=False, g_normal=9.81)
    assert columns["discharge"] == pytest.approx(config.inflow.discharge, rel=0.03)


def test_closed_cases_build_no_open_boundaries(tmp_path):
    from taichi_sph.assemble import build_solver
    from taichi_sph.runtime import ensure_taichi
    ensure_taichi()
    _, _, closed = build_solver(load(DATA.parent.parent / "cases" / "hydrostatic.toml"))
    assert closed.boundaries is None and "open_boundaries" not in closed.passes
    _, _, open_ = build_solver(load(BUFFERS))
    assert open_.passes["open_boundaries"] == ["inflow_buffer", "outflow_buffer_tailwater"]


@pytest.mark.parametrize("start,water", [(0.03, 0.042), (0.042, 0.03)])
def test_inflow_depth_follows_the_water_in_front_of_it(tmp_path, start, water):
    """depth_control = follow: the buffer starts at one depth in front of water of another, at rest in the
    frame of the discharge; it takes the water's depth (within a row) and still delivers q."""
    q = 0.015
    from taichi_sph.assemble import assemble
    config = load(BUFFERS, {"inflow.depth_control": "follow", "inflow.depth": start, "outflow.tailwater_depth": water,
                            "fluid_blocks[0].upper": [0.3, water], "fluid_blocks[0].velocity": [q / water, 0.0],
                            "time.end": 0.4, "output.directory": str(tmp_path / "run")})
    (tmp_path / "run").mkdir()
    sim, _ = assemble(config, tmp_path / "run")
    boundaries = sim.solver.boundaries
    # before a row has switched, the rows' pressure is already that of the water in front: hydrostatic under
    # its depth (volume per length near the face), not under the rows' own top
    boundaries._follow_depth()
    from taichi_sph.physics.hydrostatic import hydrostatic_density
    spec = sim.solver.spec
    expected = hydrostatic_density(0.5 * boundaries.row_height, water, spec.rho0, spec.B, spec.gamma, spec.gravity[-1])
    assert boundaries.row_density[0] == pytest.approx(float(expected), abs=0.05 * abs(expected - spec.rho0))
    summary = sim.run()
    assert boundaries.inflow_depth() == pytest.approx(water, abs=boundaries.row_height)
    created = sim.solver.mass_balance()["created_mass"] / (1000.0 * summary.end_time)
    assert created == pytest.approx(q, rel=0.05)


@pytest.mark.slow
def test_free_outfall_brink_depth(tmp_path):
    """A subcritical stream falling off the end of a horizontal bed: the depth at the brink against Rouse's
    (1936) y_b = 0.715 y_c, at another discharge and spacing than benchmarks/open_boundaries.py's first run."""
    import sys
    from helpers import ROOT
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from open_boundaries import outfall
    m, _ = outfall(0.012, 0.0025, tmp_path / "run")
    assert m["brink"] == pytest.approx(0.715, rel=0.05)
    assert m["upstream"] > 1.0  # the approach is subcritical
    assert 0.9 < m["q_out"] / m["q_in"] <= 1.0  # at 3 s the reach still fills (measured 0.955)


def test_table_profile_from_an_earlier_runs_statistics(tmp_path):
    """inflow.table = an earlier run's run.h5: its averaged u(z), scaled to the discharge."""
    from taichi_sph.assemble import prepare
    from taichi_sph.io.hdf5 import HDF5Writer
    meta = {"case_toml": "", "case_name": "t", "derived": {"dp": 0.003, "rho0": 1000.0, "mass": 0.009},
            "resolved_config": {}, "domain_lower": np.zeros(2), "domain_upper": np.ones(2),
            "periodic": np.array([1, 0], np.int8), "dimension": 2, "mass": 0.009}
    w = HDF5Writer(tmp_path / "run.h5", meta)
    n = 3
    w.write_frame(0, 0.0, 0, {"position": np.zeros((n, 2)), "velocity": np.zeros((n, 2)), "density": np.full(n, 1e3),
                              "pressure": np.zeros(n), "acceleration": np.zeros((n, 2)), "kind": np.zeros(n, np.int8)})
    z = (np.arange(20) + 0.5) * 0.002
    w.write_statistics({"profiles": {"z": z, "u": np.sqrt(z), "total_stress": np.ones(20)},
                        "scalars": {"depth": 0.04, "turbulence": "none"}})
    w.close()
    case = tmp_path / "from_run.toml"
    case.write_text(BUFFERS.read_text().replace('depth = 0.03\n[outflow]', 'depth = 0.03\nprofile = "table"\ntable = "run.h5"\n[outflow]'))
    layout = prepare(load(case))[1].inflow
    assert layout.discharge == pytest.approx(0.015, rel=1e-12)
    expected = np.interp(layout.z, z, np.sqrt(z))
    np.testing.assert_allclose(layout.u / layout.u[-1], expected / expected[-1], rtol=1e-12)
    (tmp_path / "empty.h5").write_bytes(b"not hdf5")
    with pytest.raises(ConfigError, match="inflow.table"):
        load(case, {"inflow.table": "empty.h5"})


@pytest.mark.parametrize("length, dp", [(0.5, 0.0025), (0.5, 0.003), (0.93, 0.004)])
def test_free_outfall_brink_is_the_last_bed_column(length, dp):
    """The free outfall's brink (boundaries.outfall_brink, where a particle below the bed's level leaves the run and
    the bed's guard stops looking) is the centre of the last column of bed particles the scene builds, whether the
    bed's length is a whole number of spacings (0.5 m / 2.5 mm: half a spacing before x_out) or not (0.5 m / 3 mm:
    1.17 spacings before it, and the weir's 0.93 m / 4 mm: one, where a particle past the column centre but before
    x_out - dp/2 once stopped the run at the wall guard)."""
    from taichi_sph.boundaries import WALL, outfall_brink
    from taichi_sph.parameters import derive
    from taichi_sph.scenes import build_scene

    config = load(DATA / "outfall.toml", {"domain.upper": [length, 0.1], "fluid_blocks[0].upper": [length, 0.03],
                                          "particles.spacing": dp})
    scene = build_scene(config, derive(config))
    walls = scene.position[scene.kind == WALL]
    bed_top = walls[(walls[:, 1] < 0.0) & (walls[:, 1] > -dp)]
    assert outfall_brink(0.0, length, dp) == pytest.approx(bed_top[:, 0].max(), abs=1e-12)
    assert length - 1.5 * dp < outfall_brink(0.0, length, dp) <= length - 0.5 * dp + 1e-12


def test_outflow_buffer_particles_do_not_move_into_the_bed(tmp_path):
    """A buffer particle feels no wall: on the bed's first fluid row it takes the fluid's velocity, but not its
    motion towards the bed (the fluid next to a bed dips a little below that row, more with the hydrostatic
    split, and outflow particles that followed it sank through the bed of the long flume); above that row, and
    along x, it takes the fluid's velocity as it is."""
    from taichi_sph.assemble import assemble
    from taichi_sph.boundaries import FLUID, OUTFLOW
    (tmp_path / "run").mkdir()
    sim, _ = assemble(load(BUFFERS, {"output.directory": str(tmp_path / "run"), "time.end": 0.1}), tmp_path / "run")
    sim.run()  # the stream (0.5 m/s) fills the outflow buffer
    solver = sim.solver
    solver._build_neighbours()
    p = solver.particles
    kind = p.kind.to_numpy()
    velocity = p.velocity.to_numpy()
    velocity[kind == FLUID] = [0.5, -0.05]  # all the fluid moving down
    p.velocity.from_numpy(velocity)
    solver.boundaries._extrapolate_outflow()
    v, z = p.velocity.to_numpy()[kind == OUTFLOW], p.position.to_numpy()[kind == OUTFLOW, -1]
    dp = solver.spec.dp
    took = np.abs(v[:, 0] - 0.5) < 1e-9  # those with fluid within reach (the far end's keep their own)
    low = z <= dp / 2 + 1e-12
    assert (took & low).any() and (took & ~low).sum() >= 3
    assert np.all(v[took & low, 1] == 0.0)
    assert v[took & ~low, 1] == pytest.approx(-0.05, rel=1e-9)


@pytest.mark.parametrize("tailwater", [0.042, 0.021])
def test_tailwater_buffer_holds_its_depth(tmp_path, tailwater):
    """Water 30 mm deep arrives at a tailwater set 4 rows above it (the buffer lays rows above the water up to
    the tailwater's surface, so the fluid in front meets a column of the tailwater's depth, not only its
    pressure) or 3 rows below it (the buffer's particles above the surface leave). The fill particles are no
    fluid mass: the fluid counted still equals start + created - removed."""
    from taichi_sph.assemble import assemble
    from taichi_sph.boundaries import FLUID, OUTFLOW
    (tmp_path / "run").mkdir()
    sim, _ = assemble(load(BUFFERS, {"outflow.tailwater_depth": tailwater, "time.end": 0.05,
                                     "output.directory": str(tmp_path / "run")}), tmp_path / "run")
    start = int(np.count_nonzero(sim.solver.particles.kind.to_numpy()[:sim.solver.particles.count[None]] == FLUID))
    sim.run()
    b = sim.solver.boundaries
    p = sim.solver.particles
    n = p.count[None]
    kind, position = p.kind.to_numpy()[:n], p.position.to_numpy()[:n]
    z = position[kind == OUTFLOW, 1]
    dz = b.tail_dz
    assert z.max() <= tailwater + 0.5 * dz + 1e-12
    totals = b.totals()
    if tailwater > 0.03:
        assert totals["filled"] > 0
        assert z.max() >= tailwater - dz  # the top row of the tailwater is there
        # every row of the tailwater holds buffer particles over the buffer's first half
        near = position[kind == OUTFLOW, 0] < b.outflow_x + 0.5 * b.outflow_length
        rows = np.floor(z[near] / dz).astype(int)
        assert set(range(int(round(tailwater / dz)))) <= set(rows.tolist())
    else:
        assert totals["filled"] == 0
    assert np.count_nonzero(kind == FLUID) == start + totals["created"] - totals["removed"]

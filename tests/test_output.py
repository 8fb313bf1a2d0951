"""Output: HDF5 layout and flushing, ParaView files, restart to round-off, clean interruption."""
import json

import h5py
import meshio
import numpy as np
import pytest

from helpers import CASES, frames
from taichi_sph.cli import main

POISEUILLE = str(CASES / "poiseuille.toml")


def test_run_file_layout_and_paraview_series(tmp_path, capsys):
    out = tmp_path / "run"
    assert main([POISEUILLE, "--out", str(out), "--t-end", "0.1", "--quiet"]) == 0
    assert "done: t = 0.1 s" in capsys.readouterr().out
    with h5py.File(out / "run.h5") as f:
        assert f.attrs["case_toml"] == (CASES / "poiseuille.toml").read_text()
        resolved = json.loads(f.attrs["resolved_config"])
        assert resolved["particles"]["kernel"] == "cubic_spline" and resolved["time"]["end"] == 0.1
        assert json.loads(f.attrs["derived"])["n_fluid"] > 0
        assert f.attrs["code_version"]
        names = sorted(f["frames"])
        assert len(names) == 3  # t = 0, 0.05, 0.1
        assert [f["frames"][n].attrs["time"] for n in names] == pytest.approx([0.0, 0.05, 0.1])
        d = f["diagnostics"]
        steps = d["step"][:]
        assert np.all(np.diff(steps) == 1) and steps[-1] == f["frames"][names[-1]].attrs["step"]
        assert d["time"][-1] == pytest.approx(0.1) and np.all(d["dt"][:] > 0)
        assert np.all(d["kinetic_energy"][1:] > 0)
        assert d["kinetic_energy"].attrs["units"] == "J/m" and d["dt"].attrs["units"] == "s"
        frame = f["frames"][names[-1]]  # every dataset carries its unit (taichi_sph/fields.py)
        assert {k: frame[k].attrs["units"] for k in frame} == {
            "position": "m", "velocity": "m/s", "density": "kg/m^3", "pressure": "Pa", "acceleration": "m/s^2",
            "kind": "-"}
    pvd = (out / "run.pvd").read_text()
    assert pvd.count("<DataSet") == 3
    assert "point data units (SI, see taichi_sph/fields.py): position m, velocity m/s, density kg/m^3" in pvd
    mesh = meshio.read(out / "vtu" / "frame_000002.vtu")
    assert set(mesh.point_data) == {"velocity", "density", "pressure", "kind"}
    assert mesh.point_data["velocity"].shape[1] == 3 and mesh.points.shape[1] == 3


def test_restart_matches_uninterrupted_run(tmp_path):
    full, part = tmp_path / "full", tmp_path / "part"
    assert main([POISEUILLE, "--out", str(full), "--t-end", "0.2", "--quiet"]) == 0
    assert main([POISEUILLE, "--out", str(part), "--t-end", "0.1", "--quiet"]) == 0
    assert main([POISEUILLE, "--restart", str(part / "run.h5"), "--t-end", "0.2", "--quiet"]) == 0
    a, b = frames(full / "run.h5"), frames(part / "run.h5")
    assert [t for t, _ in a] == pytest.approx([t for t, _ in b])
    for key in ("position", "velocity", "density", "acceleration"):
        np.testing.assert_allclose(b[-1][1][key], a[-1][1][key], rtol=1e-12, atol=1e-18)
    with h5py.File(full / "run.h5") as fa, h5py.File(part / "run.h5") as fb:
        np.testing.assert_array_equal(fa["diagnostics/step"][:], fb["diagnostics/step"][:])
        np.testing.assert_allclose(fa["diagnostics/dt"][:], fb["diagnostics/dt"][:], rtol=1e-12)
    assert (part / "run.pvd").read_text().count("<DataSet") == 5


def test_restart_refuses_another_case(tmp_path, capsys):
    out = tmp_path / "p"
    assert main([POISEUILLE, "--out", str(out), "--t-end", "0.05", "--quiet"]) == 0
    code = main([str(CASES / "hydrostatic.toml"), "--restart", str(out / "run.h5"), "--t-end", "1.0"])
    err = capsys.readouterr().err
    assert code == 2 and "different case" in err and len(err.strip().splitlines()) == 1


def test_restart_refuses_a_corrupt_file(tmp_path, capsys):
    bad = tmp_path / "run.h5"
    bad.write_bytes(b"\x89HDF\r\n\x1a\n" + b"garbage" * 100)
    assert main([POISEUILLE, "--restart", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "not a readable HDF5 file" in err and "Traceback" not in err


def test_interrupted_run_leaves_readable_output(tmp_path):
    from taichi_sph.assemble import assemble
    from taichi_sph.config import load

    config = load(POISEUILLE, {"time.end": 0.5, "output.interval": 0.02})
    calls = []

    def interrupt(progress):
        calls.append(progress)
        if progress.time > 0.05:
            raise KeyboardInterrupt

    sim, _ = assemble(config, tmp_path, progress=interrupt)
    sim.progress_interval = 0.0
    summary = sim.run()
    assert summary.interrupted and 0.05 < summary.end_time < 0.5
    run = frames(tmp_path / "run.h5")
    assert len(run) >= 3 and all(len(s["position"]) == len(run[0][1]["position"]) for _, s in run)
    with h5py.File(tmp_path / "run.h5") as f:
        assert f["diagnostics/time"][-1] == pytest.approx(summary.end_time)


def movie_frames(tmp_path, case: str, interval: float, movie: str, *options) -> list:
    """The frames of the in-run movie of cases/CASE with [output.movie] keys ``movie`` (and no particle frames),
    run with ``options``; the output folder must hold the movie alone."""
    import imageio.v2 as iio

    text = (CASES / case).read_text().replace(
        f"[output]\ninterval = {interval:g}",
        f'[output]\ninterval = {interval:g}\nformats = []\n\n[output.movie]\nfile = "m.gif"\n{movie}')
    path = tmp_path / "m.toml"
    path.write_text(text)
    out = tmp_path / "run"
    assert main([str(path), "--out", str(out), "--quiet", "--overwrite", *options]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["m.gif"]
    return iio.mimread(out / "m.gif")


def test_in_run_movie_without_particle_frames(tmp_path):
    frames_read = movie_frames(tmp_path, "dam_break.toml", 0.05, "interval = 0.02\nwidth = 200\nfps = 10",
                               "--dp", "0.1", "--t-end", "0.1")
    assert len(frames_read) == 6  # t = 0, 0.02, ..., 0.1
    assert frames_read[0].shape[1] == 200


def test_in_run_movie_draws_the_free_surface(tmp_path):
    """output.movie.surface: each frame carries the surface line of its own state, one level line across the tank
    of still water; without the key there is none."""
    from taichi_sph.render.raster import SURFACE

    def surface_pixels(surface: bool):
        movie = "interval = 0.01\nwidth = 400\nfps = 10" + ("\nsurface = true" if surface else "")
        img = movie_frames(tmp_path, "hydrostatic.toml", 0.1, movie, "--dp", "0.05", "--t-end", "0.01")[0]
        return np.abs(img[..., :3].astype(int) - np.array(SURFACE)).max(axis=2) <= 8  # GIF palettes move colours a little

    line = surface_pixels(True)
    rows = np.flatnonzero(line.sum(axis=1) > 0.5 * line.sum(axis=1).max())
    assert line.sum() > 100 and rows.size and rows.max() - rows.min() <= 4
    assert surface_pixels(False).sum() == 0


def _complete(path):
    """Every frame of a run file, each with every dataset readable and one row per particle."""
    run = frames(path)
    for _, state in run:
        assert {"position", "velocity", "density", "pressure", "acceleration", "kind"} <= set(state)
        assert len({len(v) for v in state.values()}) == 1
    return run


def test_vtu_frames_are_written_under_a_temporary_name(tmp_path, monkeypatch):
    from taichi_sph.io.paraview import ParaViewWriter

    writer = ParaViewWriter(tmp_path, ("velocity",), 1000.0)
    state = {"position": np.zeros((4, 2)), "velocity": np.ones((4, 2))}
    writer.write_frame(0, 0.0, 0, state)

    def killed(self, path, *a, **k):  # the process stops half way through the file
        with open(path, "wb") as f:
            f.write(b"<?xml version")
        raise KeyboardInterrupt

    monkeypatch.setattr(meshio.Mesh, "write", killed)
    with pytest.raises(KeyboardInterrupt):
        writer.write_frame(1, 0.1, 10, state)
    assert sorted(p.name for p in (tmp_path / "vtu").iterdir()) == ["frame_000000.vtu"]
    assert (tmp_path / "run.pvd").read_text().count("<DataSet") == 1
    meshio.read(tmp_path / "vtu" / "frame_000000.vtu")


def test_restart_rewrites_the_series_from_the_frames_that_exist(tmp_path, capsys):
    out = tmp_path / "p"
    assert main([POISEUILLE, "--out", str(out), "--t-end", "0.1", "--quiet"]) == 0
    vtu = out / "vtu"
    # a run killed while it wrote frame 2's VTU file: run.h5 has the frame, run.pvd does not, a temporary file is
    # left; plus a stray frame from a later run and a temporary run.pvd
    (vtu / "frame_000002.vtu").rename(vtu / ".frame_000002.vtu.tmp")
    pvd = (out / "run.pvd").read_text()
    (out / "run.pvd").write_text("\n".join(l for l in pvd.splitlines() if "frame_000002" not in l))
    (vtu / "frame_000007.vtu").write_text("stale")
    (out / "run.pvd.tmp").write_text("half")
    assert main([POISEUILLE, "--restart", str(out / "run.h5"), "--t-end", "0.15", "--quiet"]) == 0
    assert sorted(p.name for p in vtu.iterdir()) == [f"frame_00000{i}.vtu" for i in range(4)]
    assert not (out / "run.pvd.tmp").exists()
    listed = (out / "run.pvd").read_text()
    assert listed.count("<DataSet") == 4
    for i, t in enumerate((0.0, 0.05, 0.1, 0.15)):
        assert f'timestep="{t!r}" group="" part="0" file="vtu/frame_00000{i}.vtu"' in listed
        meshio.read(vtu / f"frame_00000{i}.vtu")


def test_restart_from_an_incomplete_last_frame(tmp_path, capsys):
    out = tmp_path / "p"
    assert main([POISEUILLE, "--out", str(out), "--t-end", "0.1", "--quiet"]) == 0
    with h5py.File(out / "run.h5", "r+") as f:  # a run killed while it wrote frame 2
        del f["frames/000002/acceleration"]
    capsys.readouterr()
    assert main([POISEUILLE, "--restart", str(out), "--t-end", "0.15", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert err.strip() == (f"warning: {out / 'run.h5'}: frame 000002 incomplete (no dataset acceleration); "
                           "restarting from frame 1 at t = 0.05 s")
    run = _complete(out / "run.h5")
    assert [t for t, _ in run] == pytest.approx([0.0, 0.05, 0.1, 0.15])
    with h5py.File(out / "run.h5") as f:
        assert f["diagnostics/step"][-1] == f["frames/000003"].attrs["step"]


def test_restart_refuses_a_file_without_a_complete_frame(tmp_path, capsys):
    out = tmp_path / "p"
    assert main([POISEUILLE, "--out", str(out), "--t-end", "0.05", "--quiet"]) == 0
    with h5py.File(out / "run.h5", "r+") as f:
        for name in f["frames"]:
            del f["frames"][name]["density"]
    capsys.readouterr()
    assert main([POISEUILLE, "--restart", str(out / "run.h5"), "--t-end", "0.1"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "no complete frame to restart from" in err and "Traceback" not in err

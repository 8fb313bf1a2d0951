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
    pvd = (out / "run.pvd").read_text()
    assert pvd.count("<DataSet") == 3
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


def test_in_run_movie_without_particle_frames(tmp_path):
    import imageio.v2 as iio

    text = (CASES / "dam_break.toml").read_text().replace(
        "[output]\ninterval = 0.05", '[output]\ninterval = 0.05\nformats = []\n\n[output.movie]\nfile = "db.gif"\n'
        'interval = 0.02\nwidth = 200\nfps = 10')
    case = tmp_path / "db.toml"
    case.write_text(text)
    out = tmp_path / "run"
    assert main([str(case), "--out", str(out), "--dp", "0.1", "--t-end", "0.1", "--quiet"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["db.gif"]
    frames_read = iio.mimread(out / "db.gif")
    assert len(frames_read) == 6  # t = 0, 0.02, ..., 0.1
    assert frames_read[0].shape[1] == 200

"""Tests of the offscreen renderer (taichi_sph.render); numpy/h5py/imageio only, no taichi."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import h5py
import imageio.v2 as iio
import numpy as np
import pytest

from taichi_sph.render import COLORMAPS, FrameRenderer, MissingFieldError, render_run
from taichi_sph.render.cli import main
from taichi_sph.render.raster import auto_limits, format_ticks, nice_ticks, rasterize_discs

VIRIDIS = COLORMAPS["viridis"]
COOLWARM = COLORMAPS["coolwarm"]


@pytest.fixture(scope="session", autouse=True)
def taichi_runtime():
    """Override the suite-wide Taichi initialisation: rendering needs no Taichi."""
    yield None


@pytest.fixture(autouse=True)
def _no_display(monkeypatch):
    """Everything must work headless."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)


def make_frame(pos, speed=None, kind=None, **extra):
    pos = np.asarray(pos, dtype=np.float64)
    n = len(pos)
    speed = np.zeros(n) if speed is None else np.asarray(speed, dtype=np.float64)
    frame = {
        "position": pos,
        "velocity": np.c_[speed, np.zeros(n)],
        "density": np.full(n, 1000.0),
        "pressure": np.zeros(n),
        "kind": np.zeros(n, np.int8) if kind is None else np.asarray(kind, np.int8),
        "acceleration": np.zeros((n, 2)),
    }
    frame.update(extra)
    return frame


def renderer(field="speed", dp=0.05, size=(240, 200), window=(0.0, 1.0, 0.0, 1.0), **kw):
    return FrameRenderer(
        field, size=size, window=window, dp=dp, rho0=1000.0,
        domain_lower=[0.0, 0.0], domain_upper=[1.0, 1.0], periodic=[0, 0], **kw,
    )


def pixel(img, r, x, z):
    u, v = r.world_to_pixel(x, z)
    return img[int(math.floor(v)), int(math.floor(u))]


# ----------------------------------------------------------------- (1) colours
def test_known_particles_colours_and_background():
    r = renderer(vmin=0.0, vmax=1.0)
    pts = [(0.2, 0.2), (0.5, 0.7), (0.8, 0.3)]
    vals = [0.0, 0.5, 1.0]
    img = r.render(make_frame(pts, vals), time=0.5)
    assert img.shape == (200, 240, 3) and img.dtype == np.uint8
    for (x, z), val in zip(pts, vals):
        expect = VIRIDIS[int(round(val * 255))]
        np.testing.assert_array_equal(pixel(img, r, x, z), expect)
    # far from every particle: the plot background
    for x, z in [(0.05, 0.95), (0.95, 0.95), (0.5, 0.05)]:
        np.testing.assert_array_equal(pixel(img, r, x, z), r.background)
    # z up: a particle at high z is drawn in the upper half of the plot
    u, v = r.world_to_pixel(0.5, 0.7)
    px, py, pw, ph = r.plot_rect
    assert v < py + ph / 2


# ----------------------------------------------------------------- (2) limits
def test_limits_map_to_ends_and_clamp():
    r = renderer("pressure", vmin=0.2, vmax=0.8)
    pts = [(0.15, 0.5), (0.38, 0.5), (0.62, 0.5), (0.85, 0.5)]
    vals = np.array([0.8, 0.2, 5.0, -3.0])  # vmax, vmin, above, below
    frame = make_frame(pts)
    frame["pressure"] = vals
    img = r.render(frame, time=0.0)
    top, bottom = VIRIDIS[-1], VIRIDIS[0]
    for (x, z), expect in zip(pts, [top, bottom, top, bottom]):
        np.testing.assert_array_equal(pixel(img, r, x, z), expect)
    assert r.limits == (0.2, 0.8)


def test_signed_field_symmetric_auto_limits():
    r = renderer("vx")
    pts = [(0.2, 0.5), (0.5, 0.5), (0.8, 0.5)]
    img = r.render(make_frame(pts, [-0.5, 0.0, 2.0]), time=0.0)
    lo, hi = r.limits
    assert lo == pytest.approx(-hi) and hi > 0
    np.testing.assert_array_equal(pixel(img, r, 0.5, 0.5), COOLWARM[128])
    assert auto_limits(np.arange(101.0), signed=False) == pytest.approx((2.0, 98.0))


# ----------------------------------------------------------------- (3) walls
def test_wall_particles_are_grey():
    r = renderer(vmin=0.0, vmax=1.0)
    pts = [(0.3, 0.5), (0.7, 0.5)]
    img = r.render(make_frame(pts, [1.0, 1.0], kind=[0, 1]), time=0.0)
    np.testing.assert_array_equal(pixel(img, r, 0.3, 0.5), VIRIDIS[-1])
    grey = pixel(img, r, 0.7, 0.5)
    np.testing.assert_array_equal(grey, r.wall_color)
    assert grey[0] == grey[1] == grey[2]
    # kind mode: fluid blue, wall grey
    rk = renderer("kind")
    img = rk.render(make_frame(pts, kind=[0, 1]), time=0.0)
    f = pixel(img, rk, 0.3, 0.5)
    assert f[2] > f[0] + 60 and f[2] > f[1] + 30
    np.testing.assert_array_equal(pixel(img, rk, 0.7, 0.5), rk.wall_color)


def test_missing_vorticity_is_a_clear_error():
    r = renderer("vorticity")
    with pytest.raises(MissingFieldError, match="vorticity"):
        r.render(make_frame([(0.5, 0.5)]), time=0.0)
    img = r.render(make_frame([(0.5, 0.5)], vorticity=np.array([3.0])), time=0.0)
    assert img.shape == (200, 240, 3)
    with pytest.raises(ValueError, match="unknown field"):
        renderer("temperature")


# ----------------------------------------------------------------- (4) anti-aliasing
def test_disc_edge_is_blended():
    bg = np.array([10.0, 20.0, 30.0])
    col = np.array([[250.0, 200.0, 40.0]])
    u0, v0, rad = 20.3, 19.7, 7.2
    img = rasterize_discs([u0], [v0], rad, col, 40, 40, background=bg).astype(float)
    jj, ii = np.mgrid[0:40, 0:40]
    cov = np.clip(rad + 0.5 - np.hypot(ii + 0.5 - u0, jj + 0.5 - v0), 0, 1)
    edge = (cov > 0.2) & (cov < 0.8)
    assert edge.sum() > 10
    lo, hi = np.minimum(bg, col[0]), np.maximum(bg, col[0])
    blended = img[edge]
    assert np.all((blended > lo) & (blended < hi))  # strictly between, every channel
    np.testing.assert_allclose(blended, bg + cov[edge][:, None] * (col[0] - bg), atol=1.0)
    np.testing.assert_array_equal(img[cov == 1], np.broadcast_to(col[0], img[cov == 1].shape))
    np.testing.assert_array_equal(img[cov == 0], np.broadcast_to(bg, img[cov == 0].shape))
    # the same through FrameRenderer: some pixel strictly between disc and background
    r = renderer(vmin=0.0, vmax=1.0, dp=0.07)
    full = r.render(make_frame([(0.513, 0.487)], [1.0]), time=0.0).astype(int)
    px, py, pw, ph = r.plot_rect
    plot = full[py : py + ph, px : px + pw]
    b, c = np.array(r.background), VIRIDIS[-1].astype(int)
    strictly = np.all((plot > np.minimum(b, c)) & (plot < np.maximum(b, c)), axis=-1)
    assert strictly.any()


def test_tiny_discs_still_show():
    img = rasterize_discs([5.5], [5.5], 0.1, np.array([[255, 255, 255]]), 11, 11, background=(0, 0, 0))
    assert img.max() == 255 and (img[..., 0] > 0).sum() >= 1


# ----------------------------------------------------------------- (5) area
@pytest.mark.parametrize("dp", [0.04, 0.15])
def test_disc_area_matches_pi_r2(dp):
    r = renderer(vmin=0.0, vmax=1.0, dp=dp, size=(320, 280))
    img = r.render(make_frame([(0.4837, 0.5219)], [1.0]), time=0.0).astype(float)
    px, py, pw, ph = r.plot_rect
    plot = img[py : py + ph, px : px + pw]
    bg, col = np.array(r.background, float), VIRIDIS[-1].astype(float)
    alpha = (plot[..., 0] - bg[0]) / (col[0] - bg[0])
    rad = 0.5 * dp * r.scale
    expect = math.pi * rad**2
    assert rad > 3
    assert alpha.sum() == pytest.approx(expect, rel=0.10)
    assert (alpha >= 0.5).sum() == pytest.approx(expect, rel=0.10)


# ----------------------------------------------------------------- periodic copies
def test_periodic_copies_wrap_around():
    kw = dict(size=(240, 200), window=(0.0, 1.0, 0.0, 1.0), dp=0.08, rho0=1000.0,
              domain_lower=[0.0, 0.0], domain_upper=[1.0, 1.0], periodic=[1, 0], vmin=0.0, vmax=1.0)
    frame = make_frame([(0.99, 0.5)], [1.0])
    plain = FrameRenderer("speed", **kw).render(frame, 0.0)
    r = FrameRenderer("speed", periodic_copies=True, **kw)
    wrapped = r.render(frame, 0.0)
    # the copy at x = -0.01 covers the left edge of the window
    np.testing.assert_array_equal(pixel(wrapped, r, 0.005, 0.5), VIRIDIS[-1])
    np.testing.assert_array_equal(pixel(plain, r, 0.005, 0.5), r.background)


def test_auto_window_includes_walls_and_fit_height():
    frame = make_frame([(0.5, 0.5), (0.5, -0.1)], kind=[0, 1])
    r = FrameRenderer("speed", size=(300, None), dp=0.02, domain_lower=[0, 0], domain_upper=[1, 1],
                      periodic=[1, 0])
    img = r.render(frame, 0.0)
    xmin, xmax, zmin, zmax = r.window
    assert (xmin, xmax) == (0.0, 1.0)  # periodic axis: exactly the domain
    assert zmin == pytest.approx(-0.11) and zmax == pytest.approx(1.0)
    assert img.shape[1] == 300 and img.shape[0] % 2 == 0 and img.shape[0] > 200


# ----------------------------------------------------------------- text, ticks, axes: nothing overlaps
def test_ticks():
    np.testing.assert_allclose(nice_ticks(0.0, 1.0, 6), [0, 0.2, 0.4, 0.6, 0.8, 1.0])
    assert format_ticks(nice_ticks(0.0, 2e4, 5), 0.0, 2e4) == (["0", "0.5", "1.0", "1.5", "2.0"], 4)


def _wide_channel():
    """A periodic channel 1 m long and 0.2 m deep over 3 wall layers (the shape of the benchmark's frame)."""
    x, z = np.meshgrid(np.arange(0.001, 1.0, 0.01), np.arange(-0.025, 0.2, 0.01))
    pos = np.c_[x.ravel(), z.ravel()]
    frame = make_frame(pos, speed=np.clip(pos[:, 1], 0, None) * 3, kind=(pos[:, 1] < 0).astype(np.int8))
    return frame, dict(dp=0.01, domain_lower=[0, 0], domain_upper=[1.0, 0.2], periodic=[1, 0])


def _dam_break():
    """The dam-break tank, 4 m x 3 m, a 1 m x 2 m column at the left wall."""
    x, z = np.meshgrid(np.arange(0.025, 1.0, 0.05), np.arange(0.025, 2.0, 0.05))
    wall = np.r_[np.c_[np.full(60, -0.025), np.linspace(0, 3, 60)], np.c_[np.linspace(0, 4, 80), np.full(80, -0.025)]]
    pos = np.r_[np.c_[x.ravel(), z.ravel()], wall]
    kind = np.r_[np.zeros(x.size), np.ones(len(wall))].astype(np.int8)
    frame = make_frame(pos, speed=pos[:, 1] * 1.5, kind=kind)
    frame["pressure"] = 9810.0 * np.clip(2.0 - pos[:, 1], 0, None)  # kPa: the bar label gets an exponent
    return frame, dict(dp=0.05, domain_lower=[0, 0], domain_upper=[4.0, 3.0], periodic=[0, 0])


@pytest.mark.parametrize("scene", [_dam_break, _wide_channel])
@pytest.mark.parametrize("field, size", [("speed", (1280, 400)), ("pressure", (640, 480)), ("density_error", (900, 600)),
                                         ("kind", (1280, None)), ("vx", (300, 200))])
def test_axes_labels_and_colour_bar_do_not_overlap(scene, field, size):
    frame, kw = scene()
    r = FrameRenderer(field, size=size, **kw)
    img = r.render(frame, time=12.345)
    names = [name for name, _ in r.boxes]
    assert {"plot", "time", "label"} <= set(names)
    assert ("legend" if field == "kind" else "colorbar") in names
    if size[0] >= 640:  # room for the axes: both labelled, in metres, with at least three ticks on x
        assert {"x label", "z label"} <= set(names) and names.count("x tick") >= 3 and names.count("z tick") >= 2
        if field != "kind":
            assert names.count("colorbar tick") >= 2
    h, w = img.shape[:2]
    for k, (a, box) in enumerate(r.boxes):
        assert 0 <= box[0] < box[2] <= w and 0 <= box[1] < box[3] <= h, (a, box)
        for b, other in r.boxes[k + 1:]:
            assert not (box[0] < other[2] and other[0] < box[2] and box[1] < other[3] and other[1] < box[3]), (a, box, b, other)
    # every text box holds drawn text: some of its pixels have the text colour's brightness
    for name, (x0, y0, x1, y1) in r.boxes:
        if name not in ("plot", "colorbar", "legend"):
            assert img[y0:y1, x0:x1].max() > 150, name


def test_axis_ticks_sit_at_their_coordinates():
    frame, kw = _dam_break()
    r = FrameRenderer("speed", size=(1280, 400), **kw)
    r.render(frame, 0.0)
    px, py, pw, ph = r.plot_rect
    x_ticks = [box for name, box in r.boxes if name == "x tick"]
    centres = sorted(0.5 * (b[0] + b[2]) for b in x_ticks)
    u, _ = r.world_to_pixel(np.array([0.0, 1.0, 2.0, 3.0, 4.0]), 0.0)
    assert len(centres) == 5 and np.allclose(centres, u, atol=2.0)  # labels 0, 1, 2, 3, 4 m under their ticks
    assert all(b[1] > py + ph for b in x_ticks)


# ----------------------------------------------------------------- HDF5 runs
def write_run(path, nframes=3, n=120, with_vorticity=False):
    rng = np.random.default_rng(0)
    with h5py.File(path, "w") as f:
        f.attrs["code_version"] = "test"
        f.attrs["case_name"] = "tiny"
        f.attrs["case_toml"] = ""
        f.attrs["dimension"] = 2
        f.attrs["derived"] = json.dumps({"dp": 0.02, "h": 0.026, "rho0": 1000.0, "c0": 20.0})
        f.attrs["domain_lower"] = np.array([0.0, 0.0])
        f.attrs["domain_upper"] = np.array([0.4, 0.2])
        f.attrs["periodic"] = np.array([1, 0], np.int8)
        fr = f.create_group("frames")
        for k in range(nframes):
            g = fr.create_group(f"{k:06d}")
            g.attrs["time"] = 0.1 * k
            g.attrs["step"] = 10 * k
            pos = np.c_[rng.uniform(0, 0.4, n), rng.uniform(-0.04, 0.2, n)]
            kind = (pos[:, 1] < 0).astype(np.int8)
            g["position"] = pos
            g["velocity"] = rng.normal(0, 0.1 * (k + 1), (n, 2))
            g["density"] = 1000 + rng.normal(0, 1, n)
            g["pressure"] = rng.uniform(0, 100, n)
            g["kind"] = kind
            g["acceleration"] = np.zeros((n, 2))
            if with_vorticity:
                g["vorticity"] = rng.normal(0, 1, n)
        f.create_group("diagnostics")
    return path


def test_cli_writes_mp4_and_gif(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    write_run(run_dir / "run.h5")
    mp4 = tmp_path / "m.mp4"
    assert main([str(run_dir), "--out", str(mp4), "--size", "160x96", "--fps", "10", "--quiet"]) == 0
    with iio.get_reader(str(mp4), format="FFMPEG") as rd:
        frames = [fr for fr in rd]
    assert len(frames) == 3
    assert all(fr.shape == (96, 160, 3) for fr in frames)
    gif = tmp_path / "m.gif"
    assert main([str(run_dir / "run.h5"), "--out", str(gif), "--size", "160x96", "--field", "pressure",
                 "--quiet"]) == 0
    g = iio.mimread(str(gif))
    assert len(g) == 3 and all(fr.shape[:2] == (96, 160) for fr in g)
    assert not list(tmp_path.glob(".*partial*"))


def test_render_run_pngs_and_global_limits(tmp_path):
    path = write_run(tmp_path / "run.h5", with_vorticity=True)
    calls = []
    out = tmp_path / "png"
    summary = render_run(path, field="vx", out=str(out) + "/", size=(128, 64), frames=slice(0, 3),
                         progress=lambda k, n, t: calls.append((k, n)))
    assert summary["frames"] == 3 and summary["fps"] > 0
    assert len(list(out.glob("frame_*.png"))) == 3
    assert calls[-1] == (3, 3)
    # limits come from all selected frames: the last frame has the widest spread
    with h5py.File(path) as f:
        v0 = f["frames/000000/velocity"][:, 0]
    assert summary["vmax"] > np.percentile(np.abs(v0), 98)
    assert summary["vmin"] == pytest.approx(-summary["vmax"])
    img = iio.imread(out / "frame_000000.png")
    assert img.shape[:2] == (64, 128)
    s2 = render_run(path, field="vorticity", out=str(tmp_path / "v_%03d.png"), size=(128, 64), frames=[2])
    assert s2["files"] == [str(tmp_path / "v_002.png")]


# ----------------------------------------------------------------- (8) bad input
def _one_error_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("error: ")
    assert "Traceback" not in err[0]
    return err[0]


def test_bad_input_returns_2(tmp_path, capsys):
    run = write_run(tmp_path / "run.h5")
    out = tmp_path / "out" / "x.mp4"

    assert main([str(tmp_path / "nope"), "--out", str(out)]) == 2
    assert "not found" in _one_error_line(capsys)

    bogus = tmp_path / "bogus.h5"
    bogus.write_text("this is not hdf5\n")
    assert main([str(bogus), "--out", str(out)]) == 2
    assert "HDF5" in _one_error_line(capsys)

    assert main([str(run), "--field", "temperature", "--out", str(out)]) == 2
    assert "temperature" in _one_error_line(capsys)

    assert main([str(run), "--size", "12xx", "--out", str(out)]) == 2
    assert "size" in _one_error_line(capsys)

    assert main([str(run), "--frames", "5:9", "--out", str(out)]) == 2
    assert "out of bounds" in _one_error_line(capsys)

    assert main([str(run), "--field", "vorticity", "--out", str(out)]) == 2
    assert "vorticity" in _one_error_line(capsys)

    assert main([str(run), "--bogus-option", "--out", str(out)]) == 2
    _one_error_line(capsys)

    assert main([]) == 2
    _one_error_line(capsys)

    assert not out.exists() and not (tmp_path / "out").exists()


def test_cli_window_and_periodic_copies(tmp_path):
    run = write_run(tmp_path / "run.h5")
    out = tmp_path / "f_%02d.png"
    assert main([str(run), "--out", str(out), "--size", "200", "--frames", "1:", "--window", "0,0.2,-0.05,0.2",
                 "--periodic-copies", "--vmin", "0", "--vmax", "0.5", "--quiet"]) == 0
    files = sorted(tmp_path.glob("f_*.png"))
    assert [f.name for f in files] == ["f_01.png", "f_02.png"]
    img = iio.imread(files[0])
    assert img.shape[1] == 200 and img.shape[0] % 2 == 0


def test_render_package_does_not_import_taichi():
    code = ("import sys, taichi_sph.render, taichi_sph.render.cli; "
            "sys.exit(1 if any(m == 'taichi' or m.startswith('taichi.') for m in sys.modules) else 0)")
    assert subprocess.run([sys.executable, "-c", code], cwd=str(Path(__file__).resolve().parents[1])).returncode == 0

"""Tests of the renderer on 3D frames (x, y, z; y spanwise): the slice, the projection along y, the in-run movie
and the refusal of both views in 2D. numpy/h5py/imageio only, no Taichi."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import h5py
import imageio.v2 as iio
import numpy as np
import pytest

from taichi_sph.render import COLORMAPS, FrameRenderer, render_run
from taichi_sph.render.cli import main
from taichi_sph.render.raster import SURFACE, default_slice_y

VIRIDIS = COLORMAPS["viridis"]
LOW, MID, HIGH = (tuple(int(c) for c in VIRIDIS[i]) for i in (0, 128, 255))  # speed 0, 0.5, 1 of vmin 0, vmax 1
DP = 0.1
UPPER = (1.0, 0.4, 1.0)  # 4 particle layers along y, at y = 0.05, 0.15, 0.25, 0.35
GRID = [(x, z) for x in (0.3, 0.5, 0.7) for z in (0.3, 0.5, 0.7)]  # x-z points held by two layers
BACK_ONLY = (0.15, 0.85)  # an x-z point held only by the layer y = 0.25


@pytest.fixture(scope="session", autouse=True)
def taichi_runtime():
    """Override the suite-wide Taichi initialisation: rendering needs no Taichi."""
    yield None


def frame3d(points, speed, kind=None, shuffle=True):
    """A 3D frame of particles at (x, y, z) with speed |v| = ``speed`` (along x), in a random order."""
    pos = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = len(pos)
    order = np.random.default_rng(1).permutation(n) if shuffle else np.arange(n)
    speed = np.broadcast_to(np.asarray(speed, dtype=np.float64), (n,))
    frame = {"position": pos, "velocity": np.c_[speed, np.zeros(n), np.zeros(n)], "density": np.full(n, 1000.0),
             "pressure": np.zeros(n), "acceleration": np.zeros((n, 3)),
             "kind": np.zeros(n, np.int8) if kind is None else np.asarray(kind, np.int8)}
    return {k: v[order] for k, v in frame.items()}


def two_layers(y_low_speed=0.05, y_high_speed=0.15):
    """The GRID at y_low_speed (speed 0) and again at y_high_speed (speed 1); BACK_ONLY at y = 0.25 (speed 0.5)."""
    pts = [(x, y_low_speed, z) for x, z in GRID] + [(x, y_high_speed, z) for x, z in GRID]
    pts.append((BACK_ONLY[0], 0.25, BACK_ONLY[1]))
    return frame3d(pts, [0.0] * len(GRID) + [1.0] * len(GRID) + [0.5])


def renderer3d(field="speed", periodic=(0, 0, 0), **kw):
    return FrameRenderer(field, size=(240, 200), window=(0.0, 1.0, 0.0, 1.0), vmin=0.0, vmax=1.0, dp=DP,
                         domain_lower=[0.0, 0.0, 0.0], domain_upper=UPPER, periodic=periodic, **kw)


def pixel(img, r, x, z):
    u, v = r.world_to_pixel(x, z)
    return tuple(int(c) for c in img[int(math.floor(v)), int(math.floor(u))])


def plot_colours(img, r) -> set:
    px, py, pw, ph = r.plot_rect
    return {tuple(int(c) for c in p) for p in img[py:py + ph, px:px + pw].reshape(-1, 3)}


# ----------------------------------------------------------------- the slice
@pytest.mark.parametrize("y, shown, hidden", [(0.05, LOW, HIGH), (0.15, HIGH, LOW)])
def test_slice_shows_only_its_layer(y, shown, hidden):
    r = renderer3d(slice_y=y)
    img = r.render(two_layers(), time=0.0)
    assert all(pixel(img, r, x, z) == shown for x, z in GRID)
    colours = plot_colours(img, r)
    assert hidden not in colours and MID not in colours
    assert pixel(img, r, *BACK_ONLY) == r.background
    assert r.view == "slice" and f"y = {y:g} m" in r.view_text


def test_default_slice_is_the_layer_nearest_mid_span():
    assert default_slice_y(0.0, 0.12, 0.02) == pytest.approx(0.07)  # 6 layers: mid-span lies between two
    assert default_slice_y(0.0, 0.10, 0.02) == pytest.approx(0.05)  # 5 layers: the middle one, at mid-span
    r = renderer3d()
    assert r.slice_y == pytest.approx(0.25)
    img = r.render(two_layers(), time=0.0)
    assert pixel(img, r, *BACK_ONLY) == MID
    assert plot_colours(img, r) & {LOW, HIGH} == set()


def test_slice_is_one_particle_spacing_thick():
    r = renderer3d(slice_y=0.2)
    ys = [0.2 - 0.499 * DP, 0.2 - 0.501 * DP, 0.2 + 0.499 * DP, 0.2 + 0.501 * DP, 0.2 + 1.5 * DP]
    frame = frame3d([(0.5, y, 0.5) for y in ys], 0.0, shuffle=False)
    assert r.visible(frame).tolist() == [True, False, True, False, False]
    # across a periodic y axis the slab wraps around: y = 0.39 lies 0.03 from y = 0.02
    rp = renderer3d(periodic=(0, 1, 0), slice_y=0.02)
    frame = frame3d([(0.5, y, 0.5) for y in (0.39, 0.33, 0.06)], 0.0, shuffle=False)
    assert rp.visible(frame).tolist() == [True, False, True]


def test_slice_outside_the_span_is_refused():
    with pytest.raises(ValueError, match="outside the domain's span"):
        renderer3d(slice_y=0.5)
    with pytest.raises(ValueError, match="not both"):
        renderer3d(slice_y=0.1, projection=True)


# ----------------------------------------------------------------- the projection
@pytest.mark.parametrize("y_low_speed, y_high_speed, seen, hidden",
                         [(0.05, 0.15, LOW, HIGH), (0.15, 0.05, HIGH, LOW), (0.35, 0.15, HIGH, LOW)])
def test_projection_shows_the_nearest(y_low_speed, y_high_speed, seen, hidden):
    """Seen from y_min: the layer at the smaller y hides the one behind it, whatever the particles' order."""
    r = renderer3d(projection=True)
    img = r.render(two_layers(y_low_speed, y_high_speed), time=0.0)
    assert all(pixel(img, r, x, z) == seen for x, z in GRID)
    assert hidden not in plot_colours(img, r)
    assert pixel(img, r, *BACK_ONLY) == MID  # nothing in front of it: seen through
    assert r.view == "projection" and r.view_text == "projection along y"


def test_projection_leaves_out_the_side_walls():
    pts = [(x, 0.05, z) for x, z in GRID] + [(x, -0.05, z) for x, z in GRID] + [(0.15, 0.15, 0.15)]
    kind = [0] * len(GRID) + [1] * len(GRID) + [1]  # a y_min side wall in front; an obstacle inside the span
    r = renderer3d(projection=True)
    img = r.render(frame3d(pts, 0.0, kind=kind), time=0.0)
    assert all(pixel(img, r, x, z) == LOW for x, z in GRID)
    assert pixel(img, r, 0.15, 0.15) == r.wall_color


# ----------------------------------------------------------------- 2D runs refuse both views
def test_2d_frames_refuse_slice_and_projection():
    for kw in ({"slice_y": 0.1}, {"projection": True}):
        with pytest.raises(ValueError, match="3D"):
            FrameRenderer("speed", dp=DP, domain_lower=[0.0, 0.0], domain_upper=[1.0, 1.0], **kw)


# ----------------------------------------------------------------- run files and the command line
def write_run(path, dim=3, frames=None):
    """A run file of ``frames`` (dicts as :func:`frame3d` makes them); for dim 2 a small 2D one."""
    if frames is None:
        frames = [two_layers(), two_layers()] if dim == 3 else [{
            "position": np.array([[0.2, 0.2], [0.5, 0.5]]), "velocity": np.zeros((2, 2)),
            "density": np.full(2, 1000.0), "pressure": np.zeros(2), "acceleration": np.zeros((2, 2)),
            "kind": np.zeros(2, np.int8)}]
    with h5py.File(path, "w") as f:
        f.attrs.update({"code_version": "test", "case_name": "tiny3d", "case_toml": "", "dimension": dim,
                        "derived": json.dumps({"dp": DP, "h": 0.13, "rho0": 1000.0, "c0": 20.0,
                                               "gravity": [0.0] * (dim - 1) + [-9.81]}),
                        "resolved_config": json.dumps({}), "mass": 1000.0 * DP ** dim,
                        "domain_lower": np.zeros(dim), "domain_upper": np.array(UPPER if dim == 3 else (1.0, 1.0)),
                        "periodic": np.zeros(dim, np.int8)})
        for k, frame in enumerate(frames):
            g = f.create_group(f"frames/{k:06d}")
            g.attrs["time"], g.attrs["step"] = 0.1 * k, k
            for name, value in frame.items():
                g[name] = value
        f.create_group("diagnostics")
    return path


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def test_cli_slice_and_projection_of_a_3d_run(tmp_path, capsys):
    run = write_run(tmp_path / "run.h5")
    common = ["--vmin", "0", "--vmax", "1", "--size", "240x200", "--window", "0,1,0,1", "--frames", "-1", "--quiet"]
    expect = {"slice": ({LOW}, {HIGH, MID}), "projection": ({LOW, MID}, {HIGH}), "default": ({MID}, {LOW, HIGH})}
    views = {"slice": {"slice_y": 0.05}, "projection": {"projection": True}, "default": {}}
    for name, option in (("slice", ["--slice", "0.05"]), ("projection", ["--projection"]), ("default", [])):
        out = tmp_path / f"{name}.png"
        assert main([str(run), "--out", str(out)] + option + common) == 0
        r = renderer3d(**views[name])  # the same layout as the command's
        r.prepare(two_layers())
        colours = plot_colours(iio.imread(out)[..., :3], r)
        present, absent = expect[name]
        assert present <= colours and not absent & colours, name
    assert main([str(run), "--slice", "0.05", "--projection", "--out", str(tmp_path / "x.png")]) == 2
    assert "not allowed" in _error_line(capsys)
    assert main([str(run), "--slice", "0.9", "--out", str(tmp_path / "x.png")]) == 2
    assert "outside the domain's span" in _error_line(capsys)
    assert not (tmp_path / "x.png").exists()


def test_cli_refuses_slice_and_projection_for_2d_runs(tmp_path, capsys):
    run = write_run(tmp_path / "run.h5", dim=2)
    for option in (["--slice", "0.5"], ["--projection"]):
        assert main([str(run), "--out", str(tmp_path / "x.png")] + option) == 2
        assert "for 3D runs" in _error_line(capsys)
    assert not (tmp_path / "x.png").exists()
    assert main([str(run), "--out", str(tmp_path / "x.png"), "--quiet"]) == 0  # and renders as before without them


def test_instantaneous_surface_of_the_slice_and_of_the_span(tmp_path):
    """Fluid 0.3 m deep in the layer y = 0.05 and 0.1 m deep in the three others: the slice's line at 0.3 m,
    the projection's at the span's mean, 0.15 m."""
    xs = 0.05 + DP * np.arange(10)
    pts = [(x, 0.05, z) for x in xs for z in (0.05, 0.15, 0.25)]
    pts += [(x, y, 0.05) for x in xs for y in (0.15, 0.25, 0.35)]
    run = write_run(tmp_path / "run.h5", frames=[frame3d(pts, 0.0)])
    for option, depth in (({"slice_y": 0.05}, 0.3), ({"projection": True}, 0.15)):
        out = tmp_path / "s.png"
        render_run(run, out=str(out), size=(240, 200), window=(0.0, 1.0, 0.0, 1.0), vmin=0.0, vmax=1.0,
                   surface="instantaneous", **option)
        img = iio.imread(out)[..., :3]
        r = renderer3d(**option)
        r.prepare(frame3d(pts, 0.0))
        px, py, pw, ph = r.plot_rect
        inner = img[py:py + ph, px + pw // 4:px + 3 * pw // 4]  # away from the ends of the reach
        rows = np.flatnonzero((inner == SURFACE).all(axis=2).any(axis=1)) + py
        assert rows.size, option
        z_line = r.world_to_pixel(0.5, depth)[1]
        assert abs(rows.mean() + 0.5 - z_line) < 0.25 * DP * r.scale, (option, rows, z_line)


# ----------------------------------------------------------------- the in-run movie
def test_in_run_movie_of_a_3d_run_shows_the_default_slice(tmp_path):
    from taichi_sph.render.live import MovieRecorder

    movie = SimpleNamespace(field="speed", width=240, height=200, vmin=0.0, vmax=1.0, periodic_copies=False,
                            file="m.gif", fps=10, interval=0.1, surface=False)
    config = SimpleNamespace(movie=movie, output=SimpleNamespace(interval=0.1),
                             domain=SimpleNamespace(lower=(0.0, 0.0, 0.0), upper=UPPER),
                             periodic_flags=lambda: (False, False, False))
    derived = SimpleNamespace(max_velocity=1.0, dp=DP, rho0=1000.0, support=2 * DP)
    recorder = MovieRecorder(config, derived, SimpleNamespace(state=two_layers), tmp_path)
    recorder.after_step(0.0, 0, {})
    recorder.close()
    frames = iio.mimread(tmp_path / "m.gif")
    r = recorder.renderer
    assert len(frames) == 1 and r.view == "slice" and r.slice_y == pytest.approx(0.25)
    img = frames[0][..., :3].astype(int)  # a GIF's palette may move a colour by a few levels

    def near(x, z, colour):
        return np.abs(np.array(pixel(img, r, x, z)) - colour).max() <= 8
    assert near(*BACK_ONLY, MID)  # only the layer y = 0.25
    assert all(near(x, z, r.background) for x, z in GRID)

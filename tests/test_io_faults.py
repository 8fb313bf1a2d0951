"""One run per output folder (lock, refusal, --overwrite, restart into another folder) and I/O faults (no space,
quota, permission lost, name too long): one line, exit 3, run.h5 complete to its last frame, no traceback."""
import errno
import os
import signal
import subprocess
import sys

import h5py
import pytest

from helpers import CASES, ROOT, frames
from taichi_sph.cli import EXIT_BAD_INPUT, EXIT_OUTPUT_ERROR, main
from taichi_sph.io.run_folder import FolderLock

POISEUILLE = str(CASES / "poiseuille.toml")
FIELDS = {"position", "velocity", "density", "pressure", "acceleration", "kind"}


def _one_error(capsys, warnings=False) -> str:
    """The one line on stderr (``warnings``: besides the start-up's warnings, e.g. the disk-space one)."""
    err = capsys.readouterr().err
    lines = [l for l in err.strip().splitlines() if not (warnings and l.startswith("warning: "))]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


def _complete_frames(path) -> list[float]:
    """Times of the frames of a run file, after reading every dataset of every frame."""
    run = frames(path)
    for _, state in run:
        assert FIELDS <= set(state) and len({len(v) for v in state.values()}) == 1
    return [t for t, _ in run]


# --- one run per folder ------------------------------------------------------------------------------------

def test_a_second_run_into_a_locked_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    with FolderLock(out):  # another run holds it (flock: another open file, even in this process)
        assert main([POISEUILLE, "--out", str(out), "--t-end", "0.05", "--quiet"]) == EXIT_BAD_INPUT
        line = _one_error(capsys)
        assert str(out) in line and "another run is writing into this folder" in line
        assert sorted(p.name for p in out.iterdir()) == [".lock"]  # the holder's, nothing of ours
    assert list(out.iterdir()) == []  # the lock goes with the run


def test_the_lock_dies_with_a_killed_run(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from taichi_sph.io.run_folder import FolderLock; "
         f"FolderLock({str(out)!r}).acquire(); print('held', flush=True); time.sleep(60)"],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(Exception, match=f"process {holder.pid}"):
            FolderLock(out).acquire()
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    FolderLock(out).acquire().release()  # the stale .lock file of the killed run is no obstacle


def test_a_folder_holding_a_run_is_refused_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "run"
    assert main([POISEUILLE, "--out", str(out), "--t-end", "0.1", "--quiet"]) == 0
    (out / "notes.txt").write_text("mine")
    (out / "checks.csv").write_text("from profiles")
    capsys.readouterr()
    assert main([POISEUILLE, "--out", str(out), "--t-end", "0.05", "--quiet"]) == EXIT_BAD_INPUT
    line = _one_error(capsys)
    assert str(out) in line and "holds an earlier run" in line and "--overwrite" in line
    assert len(frames(out / "run.h5")) == 3  # untouched
    assert main([POISEUILLE, "--out", str(out), "--t-end", "0.05", "--quiet", "--overwrite"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "run.h5", "run.pvd", "vtu"]
    assert sorted(p.name for p in (out / "vtu").iterdir()) == ["frame_000000.vtu", "frame_000001.vtu"]
    assert _complete_frames(out / "run.h5") == pytest.approx([0.0, 0.05])


def test_restart_into_another_folder(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main([POISEUILLE, "--out", str(a), "--t-end", "0.1", "--quiet"]) == 0
    capsys.readouterr()
    assert main([POISEUILLE, "--restart", str(a / "run.h5"), "--out", str(a), "--overwrite", "--t-end", "0.15"]) == 2
    assert "would remove the run that --restart continues" in _one_error(capsys)
    assert main([POISEUILLE, "--restart", str(a / "run.h5"), "--out", str(b), "--t-end", "0.15", "--quiet"]) == 0
    assert _complete_frames(a / "run.h5") == pytest.approx([0.0, 0.05, 0.1])  # the source is left as it was
    assert _complete_frames(b / "run.h5") == pytest.approx([0.0, 0.05, 0.1, 0.15])
    assert (b / "run.pvd").read_text().count("<DataSet") == 2  # its series starts at the restart frame
    capsys.readouterr()
    assert main([POISEUILLE, "--restart", str(a / "run.h5"), "--out", str(b), "--t-end", "0.15"]) == 2
    assert "holds an earlier run" in _one_error(capsys)


def test_bad_output_paths_are_refused_in_one_line(tmp_path, capsys):
    for out in (tmp_path / ("x" * 300), "/proc/taichi_sph_test", "/proc/self"):
        assert main([POISEUILLE, "--out", str(out), "--t-end", "0.05", "--quiet"]) == EXIT_BAD_INPUT
        assert str(out) in _one_error(capsys, warnings=True)  # /proc has "0 B free": a warning first
    assert list(tmp_path.iterdir()) == []


# --- I/O faults, injected in each writer -------------------------------------------------------------------

def _resolve(dotted: str):
    import importlib
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
            break
        except ImportError:
            continue
    for part in parts[i:]:
        obj = getattr(obj, part)
    return obj


def _failing_after(original, n: int, exc: OSError):
    """``original``, but raising ``exc`` from its (n+1)-th call on."""
    calls = []

    def fail(*args, **kwargs):
        calls.append(1)
        if len(calls) > n:
            raise exc
        return original(*args, **kwargs)
    return fail


@pytest.mark.parametrize("target, after, code, names", [
    ("taichi_sph.io.hdf5.reserve", 4, errno.ENOSPC, "run.h5"),             # the room check before a frame
    ("taichi_sph.io.hdf5.reserve", 5, errno.EDQUOT, "run.h5"),             # ... before the diagnostics
    ("taichi_sph.io.hdf5.HDF5Writer._write_frame", 2, errno.EIO, "run.h5"),  # inside HDF5: the second line
    ("meshio.Mesh.write", 1, errno.EACCES, "frame_000001.vtu"),            # permission lost on the folder
    ("meshio.Mesh.write", 2, errno.ENAMETOOLONG, "frame_000002.vtu"),
    ("pathlib.Path.write_text", 2, errno.EPERM, "run.pvd"),
])
def test_an_output_error_stops_the_run_in_one_line(tmp_path, capsys, monkeypatch, target, after, code, names):
    owner_name, _, attr = target.rpartition(".")
    owner = _resolve(owner_name)
    monkeypatch.setattr(owner, attr, _failing_after(getattr(owner, attr), after, OSError(code, os.strerror(code))))
    out = tmp_path / "run"
    assert main([POISEUILLE, "--out", str(out), "--t-end", "0.2", "--quiet"]) == EXIT_OUTPUT_ERROR
    line = _one_error(capsys)
    assert line.startswith("error: output: cannot write ") and names in line and os.strerror(code) in line
    times = _complete_frames(out / "run.h5")
    assert 1 <= len(times) < 5 and times == pytest.approx([0.05 * i for i in range(len(times))])
    with h5py.File(out / "run.h5") as f:  # the diagnostics reach the last frame
        assert f["diagnostics/step"][-1] >= f[f"frames/{len(times) - 1:06d}"].attrs["step"]
    assert not list(out.rglob("*.tmp"))  # no half-written file left behind
    if "run.h5" in names and code != errno.EIO:
        assert f"holds every frame to frame {len(times) - 1}" in line


def test_an_output_error_at_start_is_exit_3(tmp_path, capsys, monkeypatch):
    from taichi_sph.io import hdf5

    def no_room(self, path, *a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
    monkeypatch.setattr(hdf5.HDF5Writer, "__init__", no_room)
    assert main([POISEUILLE, "--out", str(tmp_path / "run"), "--quiet"]) == EXIT_OUTPUT_ERROR
    line = _one_error(capsys)
    assert line == f"error: output: cannot write {tmp_path / 'run' / 'run.h5'}: No space left on device (ENOSPC)"


# --- a real full disk ------------------------------------------------------------------------------------------

@pytest.fixture
def small_disk(tmp_path):
    """A 1 MiB tmpfs (needs the right to mount: skipped elsewhere)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    try:
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mount)], capture_output=True)
    except FileNotFoundError:
        pytest.skip("no mount command")
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode().strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], check=False)


@pytest.mark.parametrize("formats", ['["hdf5"]', '["hdf5", "vtu"]'])
def test_a_full_disk_stops_the_run_cleanly(small_disk, tmp_path, formats):
    case = tmp_path / "db.toml"
    case.write_text((CASES / "dam_break.toml").read_text().replace(
        "[output]\ninterval = 0.05", f"[output]\ninterval = 0.05\nformats = {formats}"))
    out = small_disk / "db"
    done = subprocess.run([sys.executable, "-m", "taichi_sph", str(case), "--dp", "0.1", "--t-end", "3", "--out",
                           str(out), "--quiet", "--threads", "1"], capture_output=True, text=True, cwd=ROOT,
                          timeout=300)
    assert done.returncode == EXIT_OUTPUT_ERROR, done.stderr[-2000:]
    errors = [l for l in done.stderr.splitlines()  # the start-up warns that the frames will not fit: true
              if l.strip() and not l.startswith(("[Taichi]", "warning: "))]
    assert len(errors) == 1 and "No space left on device" in errors[0], done.stderr[-2000:]
    assert "Traceback" not in done.stderr and "HDF5-DIAG" not in done.stderr
    times = _complete_frames(out / "run.h5")
    assert len(times) >= 3 and f"holds every frame to frame {len(times) - 1}" in errors[0]
    assert not list(out.rglob("*.tmp"))

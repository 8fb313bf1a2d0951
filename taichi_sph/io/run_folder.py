"""The output folder of a run: one run at a time, never two runs mixed, and room checked before each write.

- ``claim(directory, ...)`` locks the folder for the run's whole life (``flock`` on ``<folder>/.lock``: the
  kernel drops it when the process ends, however it ends) and refuses a folder that holds another run unless
  it is told to overwrite it or the run continues the one there (a restart).
- ``reserve(fd, nbytes, path)`` makes sure the next write into an open file fits on the disk and under the
  quota. HDF5 cannot survive a write that fails half way (h5py floods errors and then segfaults, taking the
  whole file state with it), so the HDF5 writer reserves the space first and stops cleanly, with the file
  intact, when it is not there.
"""
from __future__ import annotations

import ctypes
import errno
import fcntl
import os
import shutil
from pathlib import Path

LOCK_NAME = ".lock"
RUN_MARKERS = ("run.h5", "run.pvd", "vtu")  # a folder holding any of these holds a run
# what --overwrite removes besides the markers and the case's movie: leftovers of an interrupted write, and the
# files `profiles` writes into a run folder by default (they describe the old run)
RUN_LEFTOVERS = ("run.h5.partial", "run.pvd.tmp", "checks.csv", "profiles.png")


class FolderError(Exception):
    """The output folder cannot be used for this run (one line, naming the folder); nothing was written."""


def os_reason(exc: OSError) -> str:
    """The OS error of ``exc`` in a few words on one line (h5py's messages carry errno inside a long text)."""
    code = exc.errno
    if code is None:
        import re
        found = re.search(r"errno = (\d+)", str(exc))
        code = int(found.group(1)) if found else None
    if code:
        return f"{os.strerror(code)} ({errno.errorcode.get(code, 'errno ' + str(code))})"
    return " ".join(str(exc).split())[:200] or exc.__class__.__name__


def check_name(directory: Path) -> None:
    """Refuse a path the file system cannot name (a component or the whole path too long) before anything is
    created: Path.exists() and mkdir would otherwise raise in the middle of the start-up."""
    path = Path(os.path.abspath(directory))
    name_max, path_max = 255, 4096
    probe = path
    while True:  # the limits of the nearest folder that exists
        try:
            name_max = os.pathconf(probe, "PC_NAME_MAX")
            path_max = os.pathconf(probe, "PC_PATH_MAX")
            break
        except (OSError, ValueError):
            if probe.parent == probe:
                break
            probe = probe.parent
    for part in path.parts:
        if len(os.fsencode(part)) > name_max:
            raise FolderError(f"{directory}: name too long ({len(os.fsencode(part))} bytes in one folder name; "
                              f"the file system allows {name_max})")
    # the run writes vtu/frame_NNNNNN.vtu (and temporary names beside) under the folder
    longest = len(os.fsencode(str(path / "vtu" / ".frame_000000.vtu.tmp")))
    if longest >= path_max:
        raise FolderError(f"{directory}: path too long ({longest} bytes for its frame files; the file system "
                          f"allows {path_max - 1})")


def run_files(directory: Path, movie_file: str | None = None) -> list[Path]:
    """The files of an earlier run in ``directory`` (what --overwrite removes); nothing a user put there."""
    d = Path(directory)
    names = list(RUN_MARKERS) + list(RUN_LEFTOVERS)
    if movie_file:
        movie = Path(movie_file)
        names += [movie_file, str(movie.with_name(movie.stem + ".partial" + movie.suffix))]
    found = [d / n for n in names if (d / n).exists() or (d / n).is_symlink()]
    return found + sorted(d.glob("*_profiles.csv"))


def holds_run(directory: Path, movie_file: str | None = None) -> list[str]:
    """Names of the files that show ``directory`` holds a run (empty if it holds none)."""
    d = Path(directory)
    names = list(RUN_MARKERS) + ([movie_file] if movie_file else [])
    return [n for n in names if (d / n).exists()]


def remove_run(directory: Path, movie_file: str | None = None) -> None:
    for p in run_files(directory, movie_file):
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


class FolderLock:
    """An exclusive, non-blocking flock on ``<directory>/.lock``, held until release() or the process ends."""

    def __init__(self, directory: Path):
        self.directory = Path(directory)
        self.path = self.directory / LOCK_NAME
        self.fd: int | None = None

    def acquire(self) -> "FolderLock":
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            except OSError as exc:
                raise FolderError(f"{self.directory}: cannot lock the output folder ({os_reason(exc)})") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 32, 0).decode(errors="replace").strip()
                os.close(fd)
                raise FolderError(f"{self.directory}: another run is writing into this folder"
                                  + (f" (process {holder})" if holder.isdigit() else "")
                                  + "; wait for it to end or give another --out") from None
            except OSError as exc:
                os.close(fd)
                raise FolderError(f"{self.directory}: cannot lock the output folder ({os_reason(exc)})") from None
            # a run that ended between our open and our flock unlinked the file we now hold: lock the current one
            try:
                current = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                current = False
            if current:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)  # who holds it, for the refusal message
        self.fd = fd
        return self

    def release(self) -> None:
        if self.fd is None:
            return
        try:  # unlink while still holding it, so that no one locks the old file and takes it for the current one
            os.unlink(self.path)
        except OSError:
            pass
        os.close(self.fd)
        self.fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


def claim(directory: Path, *, overwrite: bool = False, continues_run: bool = False,
          movie_file: str | None = None) -> FolderLock:
    """Create and lock ``directory`` for a run; returns the held lock (release() it when the run ends).

    Raises FolderError, having written nothing, if the folder cannot be created or locked (another run holds
    it), or if it holds an earlier run and neither ``overwrite`` (remove that run's files first) nor
    ``continues_run`` (this run is the restart of the run in the folder) is given."""
    d = Path(directory)
    check_name(d)
    created = not d.exists()
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FolderError(f"{d}: cannot create the output folder ({os_reason(exc)})") from None
    lock = FolderLock(d)
    try:
        lock.acquire()
    except FolderError:
        if created:
            _remove_empty(d)
        raise
    try:
        if not continues_run:
            present = holds_run(d, movie_file)
            if present and not overwrite:
                raise FolderError(f"{d}: holds an earlier run ({', '.join(present)}); give --overwrite to replace it, "
                                  f"--restart {d / 'run.h5'} to continue it, or another --out")
            if overwrite:
                remove_run(d, movie_file)
    except OSError as exc:
        lock.release()
        raise FolderError(f"{d}: cannot remove the earlier run ({os_reason(exc)})") from None
    except BaseException:
        lock.release()
        if created:
            _remove_empty(d)
        raise
    return lock


def copy_run(source: Path, directory: Path) -> Path:
    """Copy the run file ``source`` to ``directory``/run.h5, for a restart that continues into another folder.
    The copy appears under its name only when complete; the source folder is locked meanwhile (where it can be:
    a read-only archive is copied unlocked), so a run still writing there is refused."""
    source, target = Path(source), Path(directory) / "run.h5"
    lock = FolderLock(source.parent)
    try:
        lock.acquire()
    except FolderError as exc:
        if "another run" in str(exc):
            raise FolderError(f"{source}: {str(exc).split(': ', 1)[1].split(';')[0]}; wait for it to end") from None
        lock = None
    try:
        partial = target.with_name("run.h5.partial")
        try:
            shutil.copyfile(source, partial)
            os.replace(partial, target)
        except BaseException:
            partial.unlink(missing_ok=True)
            raise
    finally:
        if lock is not None:
            lock.release()
    return target


def _remove_empty(d: Path) -> None:
    try:
        d.rmdir()
    except OSError:
        pass


# --- room before a write ------------------------------------------------------------------------------------

def _load_fallocate():
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        f = libc.fallocate
    except (OSError, AttributeError):  # not Linux: the free-space count alone
        return None
    f.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_longlong, ctypes.c_longlong]
    f.restype = ctypes.c_int
    return f


_fallocate = _load_fallocate()
_KEEP_SIZE = 0x01  # FALLOC_FL_KEEP_SIZE: allocate the blocks past the end without changing the file's size


def reserve(fd: int, nbytes: int, path) -> None:
    """Make sure ``nbytes`` can be appended to the file open as ``fd`` (for writing); OSError (ENOSPC,
    EDQUOT) naming ``path`` if not, before anything is written.

    Where the file system can, the blocks past the file's end are allocated now (fallocate, keeping the size),
    so the writes that follow cannot fail for space or quota; elsewhere the free space is counted (no quota)."""
    if _fallocate is not None:
        size = os.fstat(fd).st_size
        if _fallocate(fd, _KEEP_SIZE, size, max(1, int(nbytes))) == 0:
            return
        code = ctypes.get_errno()
        if code in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EIO):
            raise OSError(code, os.strerror(code), str(path))
        # EOPNOTSUPP, ENOSYS, ...: this file system cannot reserve; count the free space instead
    free = shutil.disk_usage(os.path.dirname(os.path.abspath(path))).free
    if free < nbytes:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

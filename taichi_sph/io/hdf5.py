"""HDF5 output: one file per run holding the case, derived values, frames and per-step diagnostics.

Layout (documented in the README):
    /                attrs: code_version, case_name, case_source, case_toml, resolved_config (JSON),
                     derived (JSON), passes (JSON), dimension, domain_lower, domain_upper, periodic, mass
    /frames/NNNNNN   attrs: time, step; datasets position, velocity, density, pressure, acceleration, kind
    /diagnostics/    step, time, dt, kinetic_energy, max_density_error, particle_count, bulk_velocity
                     (mean streamwise velocity of the fluid), one row per step
    /statistics      (channel runs) averaged profiles over z as datasets, scalars as attributes
    /diagnostic_frame  (a run stopped by a guardrail) the last state that passed the guardrails, the one
                     the failing step started from (attrs time, step, reason, message, failed_time, failed_step)
    /diagnostic_frame_failed  the state at the step that tripped the guardrail (attrs time, step, reason)
Every frame and the diagnostics up to it are flushed when written, so an interrupted run leaves a
readable file. Room for each write is reserved first (run_folder.reserve): a full disk or a quota stops the
run with OSError before HDF5 writes anything, since a write that fails inside HDF5 can crash the process.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np

from .run_folder import reserve

DIAGNOSTICS = ("step", "time", "dt", "kinetic_energy", "max_density_error", "particle_count", "bulk_velocity")
STATE_FIELDS = ("position", "velocity", "density", "pressure", "acceleration", "kind")
# room asked for besides the data of a write: HDF5's object headers, heaps and B-tree nodes (a few kB per
# object, generously), and for the diagnostics a new chunk (4096 rows of 8 bytes) per dataset
_OVERHEAD = 64 * 1024
_PER_DATASET = 8 * 1024
_NEW_CHUNKS = len(DIAGNOSTICS) * 4096 * 8


class RunFileError(Exception):
    pass


class HDF5Writer:
    def __init__(self, path: Path, metadata: dict | None = None, restart_frame: int | None = None):
        """Create ``path`` (fresh run, with ``metadata``) or reopen it to continue after ``restart_frame``."""
        self.path = Path(path)
        self.failed = False  # a write raised inside HDF5: the file is left alone from then on
        if restart_frame is None:
            self.file = h5py.File(self.path, "w", locking=False)  # readable while the run goes on
            for k, v in metadata.items():
                self.file.attrs[k] = json.dumps(v) if isinstance(v, (dict, list)) else v
            self.file.create_group("frames")
            group = self.file.create_group("diagnostics")
            for name in DIAGNOSTICS:
                dtype = np.int64 if name in ("step", "particle_count") else np.float64
                group.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype, chunks=(4096,))
        else:
            self.file = h5py.File(self.path, "r+", locking=False)
            frames = self.file["frames"]
            last_step = int(frames[frame_name(restart_frame)].attrs["step"])
            for name in list(frames):  # the frames after it, an incomplete last one among them
                if int(name) > restart_frame:
                    del frames[name]
            steps = self.file["diagnostics/step"][:]
            keep = int(np.searchsorted(steps, last_step, side="right"))
            for name in DIAGNOSTICS:
                self.file["diagnostics"][name].resize((keep,))
        self.file.flush()
        self._fd = os.open(self.path, os.O_WRONLY | os.O_CLOEXEC)  # for reserve(); HDF5 keeps its own

    def _room(self, nbytes: int):
        """Before each write: OSError (no space, quota) with the file untouched if ``nbytes`` would not fit;
        after a failed write, nothing more goes into the file."""
        if self.failed:
            raise OSError(f"{self.path}: an earlier write failed; nothing more is written to it")
        reserve(self._fd, nbytes + _OVERHEAD, self.path)

    @staticmethod
    def _size(arrays) -> int:
        return sum(np.asarray(v).nbytes + _PER_DATASET for v in arrays)

    def write_frame(self, index: int, time: float, step: int, state: dict[str, np.ndarray]):
        self._room(self._size(state.values()))
        try:
            self._write_frame(index, time, step, state)
        except Exception:
            self.failed = True
            raise

    def _write_frame(self, index, time, step, state):
        group = self.file["frames"].create_group(frame_name(index))
        group.attrs["time"] = time
        group.attrs["step"] = step
        for name, values in state.items():
            group.create_dataset(name, data=values)
        self.file.flush()

    def write_diagnostics(self, rows: dict[str, np.ndarray]):
        group = self.file["diagnostics"]
        n_new = len(rows["step"])
        if n_new == 0:
            return
        self._room(n_new * 8 * len(DIAGNOSTICS) + _NEW_CHUNKS)
        try:
            self._append(group, rows, n_new)
        except Exception:
            self.failed = True
            raise

    def _append(self, group, rows, n_new):
        for name in DIAGNOSTICS:
            ds = group[name]
            n = ds.shape[0]
            ds.resize((n + n_new,))
            ds[n:] = rows[name]
        self.file.flush()

    def write_diagnostic_frame(self, time: float, step: int, state: dict, reason: str, message: str,
                               failed: tuple | None = None):
        """A run stopped by a guardrail: /diagnostic_frame holds ``state``, the last state that passed the
        guardrails (time, step, reason, message; failed_time and failed_step of the step that tripped), and
        /diagnostic_frame_failed the state that tripped them (``failed`` = (time, step, state))."""
        self._room(self._size(state.values()) * (1 if failed is None else 2))
        try:
            self._write_diagnostic_frame(time, step, state, reason, message, failed)
        except Exception:
            self.failed = True
            raise

    def _write_diagnostic_frame(self, time, step, state, reason, message, failed):
        for name in ("diagnostic_frame", "diagnostic_frame_failed"):
            if name in self.file:
                del self.file[name]
        group = self.file.create_group("diagnostic_frame")
        group.attrs.update({"time": time, "step": step, "reason": reason, "message": message})
        for name, values in state.items():
            group.create_dataset(name, data=values)
        if failed is not None:
            failed_time, failed_step, failed_state = failed
            group.attrs.update({"failed_time": failed_time, "failed_step": failed_step})
            bad = self.file.create_group("diagnostic_frame_failed")
            bad.attrs.update({"time": failed_time, "step": failed_step, "reason": reason, "message": message})
            for name, values in failed_state.items():
                bad.create_dataset(name, data=values)
        self.file.flush()

    def write_statistics(self, results: dict):
        """Replace /statistics with the current averages (profiles as datasets, scalars as attributes)."""
        self._room(self._size(results["profiles"].values()))
        try:
            self._write_statistics(results)
        except Exception:
            self.failed = True
            raise

    def _write_statistics(self, results):
        if "statistics" in self.file:
            del self.file["statistics"]
        group = self.file.create_group("statistics")
        for name, values in results["profiles"].items():
            group.create_dataset(name, data=values)
        for name, value in results["scalars"].items():
            group.attrs[name] = value
        self.file.flush()

    def close(self):
        if self.file.id.valid:
            self.file.close()  # after a failed write too: the frames flushed before it stay readable
        fd, self._fd = getattr(self, "_fd", None), None
        if fd is not None:
            try:  # give back the room reserved past the end and not used
                os.ftruncate(fd, os.fstat(fd).st_size)
            except OSError:
                pass
            os.close(fd)


def frame_name(index: int) -> str:
    return f"{index:06d}"


def open_run(path: str | Path) -> h5py.File:
    """Open a run file (or a run folder holding run.h5) for reading, with a clear error if it is not one."""
    path = Path(path)
    if path.is_dir():
        path = path / "run.h5"
    if not path.exists():
        raise RunFileError(f"{path}: no such run file")
    try:
        f = h5py.File(path, "r", locking=False)
    except OSError:
        raise RunFileError(f"{path}: not a readable HDF5 file (corrupt or not written by taichi_sph)") from None
    if "frames" not in f or "case_toml" not in f.attrs or len(f["frames"]) == 0:
        f.close()
        raise RunFileError(f"{path}: not a taichi_sph run file with frames")
    return f


def _read_frame(g: h5py.Group, expected) -> tuple[dict | None, str]:
    """(state, "") for a complete frame: every dataset in ``expected`` readable, one row per particle, and its
    time and step; (None, what is missing) for one that a killed or failed write left incomplete."""
    for attr in ("time", "step"):
        if attr not in g.attrs:
            return None, f"no attribute {attr}"
    state = {}
    for k in expected:
        if k not in g:
            return None, f"no dataset {k}"
        try:
            state[k] = g[k][...]
        except (OSError, KeyError):
            return None, f"dataset {k} unreadable"
        if len(state[k]) != len(state.get("position", state[k])):
            return None, f"dataset {k} has {len(state[k])} rows, position {len(state['position'])}"
    state["time"] = float(g.attrs["time"])
    state["step"] = int(g.attrs["step"])
    return state, ""


def last_complete_frame(f: h5py.File) -> tuple[int, dict, list[tuple[str, str]]]:
    """(index, state, skipped): the last complete frame, and (name, what is missing) of each incomplete frame
    after it. A frame is complete when it has every dataset of a frame (those of frame 0 where that one is
    complete). RunFileError if no frame is complete."""
    names = sorted(f["frames"])
    expected = list(STATE_FIELDS)
    first = f["frames"][names[0]]
    if all(k in first for k in STATE_FIELDS):
        expected += [k for k in first if k not in STATE_FIELDS]
    skipped = []
    for name in reversed(names):
        state, missing = _read_frame(f["frames"][name], expected)
        if state is not None:
            return int(name), state, skipped
        skipped.append((name, missing))
    raise RunFileError(f"{f.filename}: no complete frame to restart from (frame {skipped[0][0]}: {skipped[0][1]})")


def last_frame(f: h5py.File) -> tuple[int, dict]:
    """The last complete frame (see last_complete_frame)."""
    index, state, _ = last_complete_frame(f)
    return index, state

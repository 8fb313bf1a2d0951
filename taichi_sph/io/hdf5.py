"""HDF5 output: one file per run (run.h5) holding the case, derived values, frames, per-step diagnostics and
the channel statistics. The layout is documented once, in :mod:`taichi_sph.io.run_file`, the one reader.

Every dataset written here carries a ``units`` attribute (SI) from :mod:`taichi_sph.fields`: a frame
dataset without an entry there is refused before anything is written. Every frame and the diagnostics up to
it are flushed when written, so an interrupted run leaves a readable file. Room for each write is reserved
first (run_folder.reserve): a full disk or a quota stops the run with OSError before HDF5 writes anything,
since a write that fails inside HDF5 can crash the process.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np

from .. import fields
from .run_folder import reserve

DIAGNOSTICS = tuple(fields.DIAGNOSTIC_UNITS)
# room asked for besides the data of a write: HDF5's object headers, heaps and B-tree nodes (a few kB per
# object, generously), and for the diagnostics a new chunk (4096 rows of 8 bytes) per dataset
_OVERHEAD = 64 * 1024
_PER_DATASET = 8 * 1024


class HDF5Writer:
    def __init__(self, path: Path, metadata: dict | None = None, restart_frame: int | None = None,
                 diagnostics: tuple = DIAGNOSTICS):
        """Create ``path`` (fresh run, with ``metadata`` and the per-step ``diagnostics`` named) or reopen it to
        continue after ``restart_frame`` (with the diagnostics it has)."""
        self.path = Path(path)
        self.diagnostics = tuple(diagnostics)
        self.failed = False  # a write raised inside HDF5: the file is left alone from then on
        if restart_frame is None:
            self.file = h5py.File(self.path, "w", locking=False)  # readable while the run goes on
            for k, v in metadata.items():
                self.file.attrs[k] = json.dumps(v) if isinstance(v, (dict, list)) else v
            self.file.create_group("frames")
            group = self.file.create_group("diagnostics")
            for name in self.diagnostics:
                dtype = np.int64 if name in ("step", "particle_count") else np.float64
                group.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype, chunks=(4096,))
                group[name].attrs["units"] = fields.diagnostic_unit(name, int(metadata.get("dimension", 2)))
        else:
            self.file = h5py.File(self.path, "r+", locking=False)
            frames = self.file["frames"]
            last_step = int(frames[frame_name(restart_frame)].attrs["step"])
            for name in list(frames):  # the frames after it, an incomplete last one among them
                if int(name) > restart_frame:
                    del frames[name]
            steps = self.file["diagnostics/step"][:]
            keep = int(np.searchsorted(steps, last_step, side="right"))
            self.diagnostics = tuple(n for n in DIAGNOSTICS if n in self.file["diagnostics"])
            for name in self.diagnostics:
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
        _check_units(state)  # before anything is written: every dataset has its unit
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
        _write_state(group, state)
        self.file.flush()

    def write_diagnostics(self, rows: dict[str, np.ndarray]):
        group = self.file["diagnostics"]
        n_new = len(rows["step"])
        if n_new == 0:
            return
        self._room(len(self.diagnostics) * 8 * (n_new + 4096))  # the rows, and a new chunk for each
        try:
            self._append(group, rows, n_new)
        except Exception:
            self.failed = True
            raise

    def _append(self, group, rows, n_new):
        for name in self.diagnostics:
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
        _check_units(state | ({} if failed is None else failed[2]))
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
        _write_state(group, state)
        if failed is not None:
            failed_time, failed_step, failed_state = failed
            group.attrs.update({"failed_time": failed_time, "failed_step": failed_step})
            bad = self.file.create_group("diagnostic_frame_failed")
            bad.attrs.update({"time": failed_time, "step": failed_step, "reason": reason, "message": message})
            _write_state(bad, failed_state)
        self.file.flush()

    def write_statistics(self, results: dict):
        """Replace /statistics with the current averages (profiles as datasets, scalars as attributes, their units
        in the attribute scalar_units) and, where ``results`` has "along" (columns, scalars and the units of
        both), the along-channel output in the group /statistics/along laid out the same way."""
        units = {name: _unit_in(fields.STATISTICS_UNITS, name) for name in results["profiles"]}
        scalar_units = {name: _unit_in(fields.STATISTICS_SCALAR_UNITS, name) for name in results["scalars"]}
        along = results.get("along")
        if along is not None:  # before anything is written: every dataset and scalar has its unit
            for name in along["columns"]:
                _unit_in(along["units"], name)
            for name in along["scalars"]:
                _unit_in(along["scalar_units"], name)
        results = results | {"units": units, "scalar_units": scalar_units}
        self._room(self._size([*results["profiles"].values(), *(along["columns"].values() if along else ())]))
        try:
            self._write_statistics(results)
        except Exception:
            self.failed = True
            raise

    def _write_statistics(self, results):
        if "statistics" in self.file:
            del self.file["statistics"]
        group = self.file.create_group("statistics")
        _fill_group(group, results["profiles"], results["units"], results["scalars"], results["scalar_units"])
        along = results.get("along")
        if along is not None:
            _fill_group(group.create_group("along"), along["columns"], along["units"], along["scalars"],
                        along["scalar_units"])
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


def _unit_in(table: dict, name: str) -> str:
    if name not in table:
        raise KeyError(f"{name!r} has no unit (taichi_sph/fields.py; along the channel analysis/along_channel.py)")
    return table[name]


def _check_units(state: dict) -> None:
    for name in state:
        fields.unit(name)


def _write_state(group, state: dict):
    for name, values in state.items():
        group.create_dataset(name, data=values)
        group[name].attrs["units"] = fields.unit(name)


def _fill_group(group, datasets: dict, units: dict, scalars: dict, scalar_units: dict) -> None:
    """Datasets with their units, and scalar attributes with theirs (as one JSON attribute)."""
    for name, values in datasets.items():
        group.create_dataset(name, data=values)
        group[name].attrs["units"] = units[name]
    for name, value in scalars.items():
        group.attrs[name] = value
    group.attrs["scalar_units"] = json.dumps(scalar_units)

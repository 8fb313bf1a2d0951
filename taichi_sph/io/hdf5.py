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
readable file.
"""
from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np

DIAGNOSTICS = ("step", "time", "dt", "kinetic_energy", "max_density_error", "particle_count", "bulk_velocity")
STATE_FIELDS = ("position", "velocity", "density", "pressure", "acceleration", "kind")


class RunFileError(Exception):
    pass


class HDF5Writer:
    def __init__(self, path: Path, metadata: dict | None = None, restart_frame: int | None = None):
        """Create ``path`` (fresh run, with ``metadata``) or reopen it to continue after ``restart_frame``."""
        self.path = Path(path)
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
            for name in list(frames):
                if int(name) > restart_frame:
                    del frames[name]
            steps = self.file["diagnostics/step"][:]
            keep = int(np.searchsorted(steps, last_step, side="right"))
            for name in DIAGNOSTICS:
                self.file["diagnostics"][name].resize((keep,))
        self.file.flush()

    def write_frame(self, index: int, time: float, step: int, state: dict[str, np.ndarray]):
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
            self.file.close()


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


def last_frame(f: h5py.File) -> tuple[int, dict]:
    name = sorted(f["frames"])[-1]
    g = f["frames"][name]
    state = {k: g[k][...] for k in STATE_FIELDS if k in g}
    state["time"] = float(g.attrs["time"])
    state["step"] = int(g.attrs["step"])
    return int(name), state

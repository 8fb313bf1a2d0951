"""Continuing a stored run: which frame, written by which case, into which folder.

``resolve(path, config, out, overwrite)`` reads the run file (io/run_file.py), takes its last complete frame
(a frame left incomplete by a killed run is skipped and listed), checks that the case is the one that wrote it
and that the frame is before time.end, and decides the output folder: the run's own (continued in place), or
``out`` (which gets a copy of the run file, see io/run_folder.copy_run). Every refusal is one line
(RestartError); nothing is written here.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config import Config, restart_differences
from .io.run_file import RunFileError, open_run


class RestartError(Exception):
    """The run cannot be continued as asked (one line naming the file)."""


@dataclass(frozen=True)
class Restart:
    source: Path            # the run file continued
    out_dir: Path           # where the continued run writes
    in_place: bool          # out_dir is the source's own folder
    index: int              # the frame it starts from
    state: dict             # that frame's arrays, with "time" and "step"
    skipped: tuple          # (frame name, what is missing) of incomplete frames after it, newest first

    def warning(self) -> str | None:
        if not self.skipped:
            return None
        return (f"warning: {self.source}: frame {', '.join(n for n, _ in reversed(self.skipped))} incomplete "
                f"({self.skipped[0][1]}); restarting from frame {self.index} at t = {self.state['time']:g} s")


def _boundary_state(diagnostics: dict, step: int) -> dict:
    """The open boundaries' cumulative created and removed mass at ``step`` (0 before the first step), and the
    tailwater's held depth and the held jump's position where the run file has them."""
    steps = diagnostics.get("step")
    if steps is None or "created_mass" not in diagnostics:
        return {}
    k = int(np.searchsorted(steps, step, side="right")) - 1
    out = {name: float(diagnostics[name][k]) if k >= 0 else 0.0 for name in ("created_mass", "removed_mass")}
    for name in ("tailwater_depth", "jump_position"):  # a tailgate's state (tailgate.py)
        if name in diagnostics and k >= 0:
            out[name] = float(diagnostics[name][k])
    return out


def _same_folder(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist (yet)
        return os.path.abspath(a) == os.path.abspath(b)


def resolve(path: str | Path, config: Config, out: str | None, overwrite: bool) -> Restart:
    try:
        with open_run(path) as f:
            stored = json.loads(f.attrs["resolved_config"])
            index, state, skipped = f.last_complete_frame()
            state |= _boundary_state(f.diagnostics(), state["step"])
    except RunFileError as exc:
        raise RestartError(str(exc)) from None
    diff = restart_differences(stored, config)
    if diff:
        raise RestartError(f"{path}: was written by a different case (differs in {', '.join(diff)})")
    if state["time"] >= config.time.end:
        raise RestartError(f"{path}: its last frame is at t = {state['time']:g} s, not before time.end = "
                           f"{config.time.end:g} s; give a later --t-end")
    source = Path(path) / "run.h5" if Path(path).is_dir() else Path(path)
    out_dir = Path(out) if out is not None else source.parent
    in_place = _same_folder(out_dir, source.parent)
    if in_place and overwrite:
        raise RestartError(f"{out_dir}: --overwrite would remove the run that --restart continues; give another --out")
    return Restart(source, out_dir, in_place, index, state, tuple(skipped))

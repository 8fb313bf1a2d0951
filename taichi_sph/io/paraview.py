"""ParaView output: one VTU file of vertex cells per frame (meshio) and a run.pvd time series.

Each file is written under a temporary name in its folder and renamed into place, so a run killed while it
writes leaves the frames before complete and no truncated file; a restart rewrites run.pvd from the frames
that exist (writing the restart frame again if it is missing) and removes what the killed run left behind.

The point arrays are the fields of output.fields, named and derived as in :mod:`taichi_sph.fields`; 2D
vectors get a zero y component (ParaView's x, y, z with z up). A VTU array carries no unit and meshio writes
no VTU FieldData, so run.pvd (a text file) opens with a comment naming the SI unit of the points and of each
array: the units of the ``units`` attributes in run.h5 and of the table in fields.py."""
from __future__ import annotations

import os
import re
from pathlib import Path

import meshio
import numpy as np

from .. import fields


def vtu_fields(state: dict[str, np.ndarray], names, rho0: float) -> dict[str, np.ndarray]:
    """The point arrays of the fields ``names`` that ``state`` can give (see fields.FIELDS)."""
    dim = state["position"].shape[1]
    out = {}
    for name in names:
        try:
            values = fields.values(state, name, rho0)
        except fields.MissingFieldError:
            continue
        if name == "kind":
            values = values.astype(np.int32)
        elif values.ndim == 2 and dim == 2:  # ParaView expects 3-component vectors
            values = np.column_stack([values[:, 0], np.zeros(len(values)), values[:, 1]])
        out[name] = values
    return out


def _points(position: np.ndarray) -> np.ndarray:
    if position.shape[1] == 2:  # 2D (x, z) -> ParaView (x, 0, z): z stays up
        return np.column_stack([position[:, 0], np.zeros(len(position)), position[:, 1]])
    return position


class ParaViewWriter:
    def __init__(self, directory: Path, fields, rho0: float, restart_frame: int | None = None):
        self.directory = Path(directory)
        self.frames_dir = self.directory / "vtu"
        self.frames_dir.mkdir(parents=True, exist_ok=True)
        self.fields, self.rho0 = tuple(fields), rho0
        self.pvd = self.directory / "run.pvd"
        self.entries: list[tuple[float, str]] = []
        self.current = self.pvd  # the file being written, for the message when a write fails
        if restart_frame is not None:
            self._restart(restart_frame)

    def _restart(self, restart_frame: int):
        """Keep the frames up to ``restart_frame`` that exist, with their times from the old run.pvd; remove the
        temporary files and the frames after it that a killed run left."""
        listed = {}
        if self.pvd.exists():
            for t, name in re.findall(r'timestep="([^"]+)"[^>]*file="([^"]+)"', self.pvd.read_text()):
                listed[name] = float(t)
        for leftover in [*self.frames_dir.glob(".*.tmp"), self.pvd.with_suffix(".pvd.tmp")]:
            leftover.unlink(missing_ok=True)
        for path in sorted(self.frames_dir.glob("frame_*.vtu")):
            found = re.fullmatch(r"frame_(\d+)\.vtu", path.name)
            if found is None:
                continue
            name = f"vtu/{path.name}"
            if int(found.group(1)) > restart_frame:
                path.unlink()
            elif name in listed:  # one written but not yet listed can only be the restart frame: see resume()
                self.entries.append((listed[name], name))

    def resume(self, index: int, time: float, step: int, state: dict[str, np.ndarray]):
        """At the start of a restart from frame ``index`` (its state): write that frame again if the run that
        wrote run.h5 was stopped before its VTU file was complete, list it, and rewrite run.pvd."""
        name = self._name(index)
        if not (self.directory / name).exists():
            self._write_vtu(index, state)
        if name not in {n for _, n in self.entries}:
            self.entries.append((time, name))
        self._write_pvd()

    @staticmethod
    def _name(index: int) -> str:
        return f"vtu/frame_{index:06d}.vtu"

    def _write_vtu(self, index: int, state: dict[str, np.ndarray]):
        n = len(state["position"])
        mesh = meshio.Mesh(_points(state["position"]), [("vertex", np.arange(n).reshape(-1, 1))],
                           point_data=vtu_fields(state, self.fields, self.rho0))
        final = self.directory / self._name(index)
        tmp = final.with_name(f".{final.name}.tmp")
        self.current = final
        try:
            mesh.write(tmp, file_format="vtu", binary=True)
            os.replace(tmp, final)  # atomic: the frame appears complete or not at all
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise

    def write_frame(self, index: int, time: float, step: int, state: dict[str, np.ndarray]):
        self._write_vtu(index, state)
        self.entries.append((time, self._name(index)))
        self._write_pvd()

    def _write_pvd(self):
        rows = "\n".join(f'    <DataSet timestep="{t!r}" group="" part="0" file="{name}"/>' for t, name in self.entries)
        units = ", ".join(f"{name} {fields.unit(name)}" for name in ("position", *self.fields))
        text = (f'<?xml version="1.0"?>\n<!-- point data units (SI, see taichi_sph/fields.py): {units} -->\n'
                '<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
                f"{rows}\n  </Collection>\n</VTKFile>\n")
        tmp = self.pvd.with_suffix(".pvd.tmp")
        self.current = self.pvd
        try:
            tmp.write_text(text)
            tmp.replace(self.pvd)  # atomic: an interrupted run never leaves a half-written series
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise

    def write_diagnostics(self, rows):
        pass  # diagnostics and statistics live in run.h5

    def write_statistics(self, results):
        pass

    def write_diagnostic_frame(self, time, step, state, reason, message, failed=None):
        pass

    def close(self):
        pass

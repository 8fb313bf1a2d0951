"""ParaView output: one VTU file of vertex cells per frame (meshio) and a run.pvd time series."""
from __future__ import annotations

import re
from pathlib import Path

import meshio
import numpy as np


def vtu_fields(state: dict[str, np.ndarray], names, rho0: float) -> dict[str, np.ndarray]:
    dim = state["position"].shape[1]
    out = {}
    for name in names:
        if name == "speed":
            out[name] = np.linalg.norm(state["velocity"], axis=1)
        elif name == "density_error":
            out[name] = state["density"] / rho0 - 1.0
        elif name == "kind":
            out[name] = state["kind"].astype(np.int32)
        elif name in state:
            values = state[name]
            if values.ndim == 2 and dim == 2:  # ParaView expects 3-component vectors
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
        if restart_frame is not None and self.pvd.exists():
            for t, name in re.findall(r'timestep="([^"]+)"[^>]*file="([^"]+)"', self.pvd.read_text()):
                if int(re.findall(r"(\d+)", name)[-1]) <= restart_frame:
                    self.entries.append((float(t), name))

    def write_frame(self, index: int, time: float, step: int, state: dict[str, np.ndarray]):
        n = len(state["position"])
        mesh = meshio.Mesh(_points(state["position"]), [("vertex", np.arange(n).reshape(-1, 1))],
                           point_data=vtu_fields(state, self.fields, self.rho0))
        name = f"vtu/frame_{index:06d}.vtu"
        mesh.write(self.directory / name, binary=True)
        self.entries.append((time, name))
        self._write_pvd()

    def _write_pvd(self):
        rows = "\n".join(f'    <DataSet timestep="{t!r}" group="" part="0" file="{name}"/>' for t, name in self.entries)
        text = ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
                f"{rows}\n  </Collection>\n</VTKFile>\n")
        tmp = self.pvd.with_suffix(".pvd.tmp")
        tmp.write_text(text)
        tmp.replace(self.pvd)  # atomic: an interrupted run never leaves a half-written series

    def write_diagnostics(self, rows):
        pass  # diagnostics and statistics live in run.h5

    def write_statistics(self, results):
        pass

    def write_diagnostic_frame(self, time, step, state, reason, message, failed=None):
        pass

    def close(self):
        pass

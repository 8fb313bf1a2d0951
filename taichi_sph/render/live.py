"""Rendering while a run goes on: the case's [output.movie] table, on its own schedule, straight to a movie
file (no particle frames need to be written). A 3D case's movie shows the default slice of
:class:`FrameRenderer` (the particle layer nearest mid-span). With ``surface`` each frame carries the free-surface
line of its own state (the along-channel columns of the particles drawn)."""
from pathlib import Path

import numpy as np

from ..analysis import along_channel
from .movie import _rows, open_writer
from .raster import FrameRenderer


class MovieRecorder:
    """A time-loop diagnostic: after a step that crosses the next movie time, render and append a frame."""

    def __init__(self, config, derived, solver, directory: Path):
        m = config.movie
        self.settings, self.solver = m, solver
        self.interval = m.interval or config.output.interval
        speed = m.field == "speed"  # its limits default to 0 .. fluid.max_velocity
        vmin = 0.0 if m.vmin is None and speed else m.vmin
        vmax = derived.max_velocity if m.vmax is None and speed else m.vmax
        self.renderer = FrameRenderer(
            m.field, size=(m.width, m.height or None), vmin=vmin, vmax=vmax, dp=derived.dp, rho0=derived.rho0,
            domain_lower=config.domain.lower, domain_upper=config.domain.upper,
            periodic=[int(p) for p in config.periodic_flags()], periodic_copies=m.periodic_copies,
            kernel_radius=derived.support)
        self.columns = None
        if m.surface:  # as `render --surface instantaneous` draws it; 3D: the slice's volume per unit span
            self.columns = along_channel.case_columns(config, derived, solver.spec.mass, span=derived.dp)
        self.path = Path(directory) / m.file
        self.partial = self.path.with_name(self.path.stem + ".partial" + self.path.suffix)
        self.writer = open_writer(self.partial, "gif" if m.file.endswith(".gif") else "movie", m.fps)
        self.next_time = 0.0
        self.frames = 0

    def after_step(self, time: float, step: int, reductions: dict) -> bool:
        if time + 1e-12 >= self.next_time:
            state = self.solver.state()
            line = None
            if self.columns is not None:
                c = self.columns
                now = along_channel.instantaneous(_rows(state, self.renderer.visible(state)), **c)
                line = along_channel.surface_line(now["x"], now["surface"], c["lower"], c["upper"], c["periodic"])
            self.writer.append_data(self.renderer.render(state, time, surface=line))
            self.frames += 1
            while self.next_time <= time + 1e-12:
                self.next_time += self.interval
        return False

    def status(self) -> str:
        return f"movie {self.frames} frames"

    def results(self) -> dict:
        return {}

    def close(self):
        """Finish the file; the movie appears under its name only when complete."""
        self.writer.close()
        if self.frames:
            self.partial.replace(self.path)
        else:
            self.partial.unlink(missing_ok=True)

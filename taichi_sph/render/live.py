"""Rendering while a run goes on: the case's [output.movie] table, on its own schedule, straight to a movie
file (no particle frames need to be written). A 3D case's movie shows the default slice of
:class:`FrameRenderer` (the particle layer nearest mid-span)."""
from pathlib import Path

from .movie import open_writer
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
        self.path = Path(directory) / m.file
        self.partial = self.path.with_name(self.path.stem + ".partial" + self.path.suffix)
        self.writer = open_writer(self.partial, "gif" if m.file.endswith(".gif") else "movie", m.fps)
        self.next_time = 0.0
        self.frames = 0

    def after_step(self, time: float, step: int, reductions: dict) -> bool:
        if time + 1e-12 >= self.next_time:
            self.writer.append_data(self.renderer.render(self.solver.state(), time))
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

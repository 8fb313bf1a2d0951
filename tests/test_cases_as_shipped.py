"""Every case in cases/ runs as shipped, with the default guardrails, to its own end (slow: minutes each).

Each case is run as a user runs it, `python -m taichi_sph cases/NAME.toml`, with only the output folder moved
into a scratch folder: exit status 0, no diagnostic frame, and the last frame at time.end (or, for the channel
cases that stop when their statistics are complete, statistics in run.h5). The dam break is the hard one: at
dx = 0.01 m it runs through the far-wall impact (t = 0.69 s), the jet's run-up to the lid and the wave thrown
back, to t = 1.6 s.
"""
import subprocess
import sys

import h5py
import pytest

from helpers import CASES, ROOT
from taichi_sph.config import load

pytestmark = pytest.mark.slow

SHIPPED = sorted(p.name for p in CASES.glob("*.toml"))


def test_every_shipped_case_is_listed():
    assert {"dam_break.toml", "hydrostatic.toml", "nichols.toml", "nichols_smagorinsky.toml",
            "open_channel_laminar.toml", "poiseuille.toml"} <= set(SHIPPED)


@pytest.mark.parametrize("name", SHIPPED)
def test_case_runs_as_shipped_to_its_end(name, tmp_path):
    config = load(CASES / name)
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "taichi_sph", str(CASES / name), "--out", str(out), "--quiet"],
                          capture_output=True, text=True, cwd=ROOT, timeout=3 * 3600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "Traceback" not in done.stderr
    with h5py.File(out / "run.h5") as f:
        assert "diagnostic_frame" not in f
        last = f["frames"][sorted(f["frames"])[-1]].attrs["time"]
        if config.statistics.enabled and config.statistics.stop_when_done:
            assert "statistics complete" in done.stdout and "statistics" in f
        else:
            assert last == pytest.approx(config.time.end, rel=1e-9)
        if name == "dam_break.toml":
            assert config.particles.spacing == 0.01 and last >= 1.5
            assert f["diagnostics/max_density_error"][:].max() < config.numerics.density_error_limit

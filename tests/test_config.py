"""Bad input: every validation error class gives one line naming file and key, exit 2, nothing written."""
import re

import pytest

from helpers import CASES
from taichi_sph.cli import main
from taichi_sph.config import ConfigError, load, parse

GOOD = """
[domain]
lower = [0.0, 0.0]
upper = [1.0, 1.0]
periodic = []
[walls]
x_min = "no_slip"
x_max = "no_slip"
z_min = "no_slip"
[[fluid_blocks]]
lower = [0.0, 0.0]
upper = [0.5, 0.5]
[particles]
spacing = 0.05
[time]
end = 0.1
"""


def edit(text, old, new):
    assert old in text, old
    return text.replace(old, new, 1)


BAD = {
    "malformed TOML": (GOOD + "\n[time\n", "", "not valid TOML"),
    "unknown section": (GOOD + "\n[turbulance]\nmodel = 'x'\n", "turbulance", "unknown section"),
    "unknown key": (edit(GOOD, "spacing = 0.05", "spacing = 0.05\nspaceing = 1.0"), "particles.spaceing", "unknown key"),
    "wrong type": (edit(GOOD, "spacing = 0.05", 'spacing = "small"'), "particles.spacing", "must be a number"),
    "bool for number": (edit(GOOD, "end = 0.1", "end = true"), "time.end", "must be a number"),
    "negative spacing": (edit(GOOD, "spacing = 0.05", "spacing = -0.05"), "particles.spacing", "must be > 0"),
    "zero spacing": (edit(GOOD, "spacing = 0.05", "spacing = 0.0"), "particles.spacing", "must be > 0"),
    "out of range": (edit(GOOD, "spacing = 0.05", "spacing = 0.05\nh_over_dp = 9.0"), "particles.h_over_dp", "must be <= 2.5"),
    "bad choice": (edit(GOOD, 'x_min = "no_slip"', 'x_min = "sticky"'), "walls.x_min", "must be one of"),
    "vector length": (edit(GOOD, "upper = [1.0, 1.0]", "upper = [1.0, 1.0, 1.0]"), "domain.upper", "list of 2 numbers"),
    "missing required": (edit(GOOD, "end = 0.1", ""), "time.end", "is required"),
    "no fluid": (GOOD.split("[[fluid_blocks]]")[0] + "[particles]\nspacing = 0.05\n[time]\nend = 0.1\n", "fluid_blocks", "at least one"),
    "fluid outside domain": (edit(GOOD, "upper = [0.5, 0.5]", "upper = [1.5, 0.5]"), "fluid_blocks[0]", "outside the domain"),
    "fluid overlapping walls": (edit(GOOD, "lower = [0.0, 0.0]\nupper = [0.5", "lower = [-0.1, 0.0]\nupper = [0.5"), "fluid_blocks[0]", "overlap the walls"),
    "inverted domain": (edit(GOOD, "upper = [1.0, 1.0]", "upper = [1.0, -1.0]"), "domain.upper", "must exceed"),
    "periodic with walls": (edit(GOOD, "periodic = []", 'periodic = ["x"]'), "walls.x_min", "periodic"),
    "periodic not a multiple": (edit(edit(edit(GOOD, "periodic = []", 'periodic = ["x"]'), 'x_min = "no_slip"', ""), 'x_max = "no_slip"', "").replace("upper = [1.0, 1.0]", "upper = [1.01, 1.0]"), "domain.upper", "whole multiple"),
    "slope and vector": (GOOD + "\n[gravity]\nslope = 0.01\nvector = [0.0, -9.81]\n", "gravity.slope", "not both"),
    "overlapping blocks": (GOOD + "\n[[fluid_blocks]]\nlower = [0.25, 0.25]\nupper = [0.75, 0.75]\n", "fluid_blocks[1]", "overlaps"),
    "spacing larger than block": (edit(GOOD, "spacing = 0.05", "spacing = 0.8"), "particles.spacing", "larger than"),
    "bad strlist": (edit(GOOD, "periodic = []", 'periodic = ["q"]'), "domain.periodic", "not one of"),
    # found by tests/test_fuzz.py (each crashed with a traceback before)
    "Tait exponent of one": (GOOD + "\n[fluid]\ngamma = 1.0\n", "fluid.gamma", "must be > 1"),
    "dimension a list": (edit(GOOD, "[domain]", "[domain]\ndimension = [2]"), "domain.dimension", "must be an integer"),
    "empty fluid blocks": ("fluid_blocks = []\n" + GOOD.split("[[fluid_blocks]]")[0] + "[particles]\nspacing = 0.05\n[time]\nend = 0.1\n", "fluid_blocks", "at least one"),
    "sound speed overflows": (GOOD + "\n[fluid]\nmax_velocity = 1e308\n", "fluid.max_velocity", "must be finite"),
    "movie colour limits inverted": (GOOD + "\n[output.movie]\nvmin = 1e9\nvmax = 1e-9\n", "output.movie.vmax",
                                     "larger than output.movie.vmin"),
    "relaxation with a corrected gradient": (GOOD + '\n[numerics]\ndensity_relaxation = "kernel_sum"\n'
                                             'pressure_gradient = "renormalised"\n', "numerics.density_relaxation",
                                             "symmetric"),
    # the 3D keys in a 2D case, and a 3D case with 2D vectors
    "side wall in 2D": (edit(GOOD, 'z_min = "no_slip"', 'z_min = "no_slip"\ny_min = "free_slip"'), "walls.y_min", "for 3D cases"),
    "periodic y in 2D": (edit(edit(edit(GOOD, "periodic = []", 'periodic = ["y"]'), 'x_min = "no_slip"', ""), 'x_max = "no_slip"', ""), "domain.periodic", "has no axis y"),
    "2D vectors in 3D": (edit(GOOD, "[domain]", "[domain]\ndimension = 3"), "domain.lower", "list of 3 numbers"),
    "dimension 4": (edit(GOOD, "[domain]", "[domain]\ndimension = 4"), "domain.dimension", "must be one of"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_case_is_rejected_with_one_line(name, tmp_path, capsys):
    text, key, message = BAD[name]
    case = tmp_path / "bad.toml"
    out = tmp_path / "out"
    case.write_text(text)
    code = main([str(case), "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    assert str(case) in err and message in err
    if key:
        assert f": {key}" in err, err
    assert not out.exists()


def test_missing_case_file(tmp_path, capsys):
    assert main([str(tmp_path / "nope.toml")]) == 2
    err = capsys.readouterr().err
    assert "no such case file" in err and len(err.strip().splitlines()) == 1


def test_unwritable_output_directory(tmp_path, capsys):
    case = tmp_path / "ok.toml"
    case.write_text(GOOD)
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert main([str(case), "--out", str(blocker / "run")]) == 2
    err = capsys.readouterr().err
    assert "output.directory" in err and "not a folder" in err


def test_bad_command_line_override(tmp_path, capsys):
    case = tmp_path / "ok.toml"
    case.write_text(GOOD)
    assert main([str(case), "--dp", "-1"]) == 2
    assert "particles.spacing" in capsys.readouterr().err
    assert main([str(case), "--dp", "abc"]) == 2


def test_defaults_and_derived_names():
    c = parse(GOOD, "good.toml")
    assert c.case.name == "good"
    assert c.output.directory == "runs/good"
    assert c.output.interval == pytest.approx(0.1 / 50)
    assert c.gravity_vector() == (0.0, -9.81)


def test_slope_gravity():
    c = parse(GOOD + "\n[gravity]\nslope = 0.004\n", "s.toml")
    gx, gz = c.gravity_vector()
    assert gx == pytest.approx(9.81 * 0.004 / (1 + 0.004 ** 2) ** 0.5)
    assert gz == pytest.approx(-9.81 / (1 + 0.004 ** 2) ** 0.5)


@pytest.mark.parametrize("case", sorted(CASES.glob("*.toml")), ids=lambda p: p.name)
def test_shipped_cases_are_valid(case):
    load(case)


def test_error_message_format():
    with pytest.raises(ConfigError) as e:
        parse(edit(GOOD, "end = 0.1", "end = -1.0"), "x.toml")
    assert re.fullmatch(r"x\.toml: time\.end: must be > 0 \(got -1\)", str(e.value))


def _bom_crlf(text: str) -> bytes:
    """As a Windows editor saves it: a UTF-8 byte order mark and CRLF line ends."""
    return b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode("utf-8")


def test_case_file_with_bom_and_crlf_is_accepted(tmp_path):
    import json

    from taichi_sph.config import restart_differences

    plain = load(CASES / "dam_break.toml")
    for name, data in (("bom", b"\xef\xbb\xbf" + (CASES / "dam_break.toml").read_bytes()),
                       ("crlf", (CASES / "dam_break.toml").read_bytes().replace(b"\n", b"\r\n")),
                       ("both", _bom_crlf((CASES / "dam_break.toml").read_text()))):
        path = tmp_path / name / "dam_break.toml"  # the case name is the file's stem
        path.parent.mkdir()
        path.write_bytes(data)
        c = load(path, {"particles.spacing": 0.02})
        assert c.particles.spacing == 0.02 and c.fluid_blocks == plain.fluid_blocks
        assert not c.toml_text.startswith("\ufeff") and "\r" not in c.toml_text  # run.h5 stores clean text
        # a run written from the plain file restarts from the saved one and the other way round
        stored = json.loads(json.dumps(plain.resolved_dict() | {"particles": c.resolved_dict()["particles"]}))
        assert restart_differences(stored, c) == []


def test_study_file_and_its_case_with_bom_and_crlf(tmp_path):
    from taichi_sph.study import load_study

    (tmp_path / "case.toml").write_bytes(_bom_crlf((CASES / "poiseuille.toml").read_text()))
    (tmp_path / "s.toml").write_bytes(_bom_crlf('[study]\r\ncase = "case.toml"\r\nmeasure = "poiseuille"\n'
                                                '[sweep]\nparticles.spacing = [1.0e-4, 5.0e-5]\n'.replace("\n", "\r\n")))
    study = load_study(tmp_path / "s.toml")
    assert len(study.runs) == 2 and not study.case_text.startswith("\ufeff")

"""The README and the docs run as written: every command line of the ```bash blocks of README.md and then of
docs/*.md (in name order), in a scratch copy of the repository layout (cases/, media/make_media.sh, the Martin
& Moyce table and the bench targets copied into a temporary folder, which is the working directory), so runs/
and every output land there and nothing in the checkout is written. A bash block of a doc may use what the
README's commands made and what its own earlier commands made, nothing else; a command that is not meant to be
run as it stands (a script that takes an hour, a command for another machine) goes into the text or a block
of another language, not into a ```bash block.

A command runs as written unless the tables below say otherwise, each entry with its reason: a shorter end
time or a coarser spacing (appended options: argparse keeps the last one), cut-down sizes for `bench`, or,
where a command has no such option, the same change made to the scratch copy's case or study file. The
placeholder STUDY.toml is replaced by a shipped study; the one command that needs a Dask cluster is skipped.
The test fails when a documented command is neither run, checked nor skipped, or when an entry of a table no
longer matches a documented command. Slow (minutes): run with `pytest -m slow tests/test_readme.py -s` to see
each command's document, exit status and wall time.
"""
from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
CI = ROOT / ".ci" / "run"
PREFIX = "python -m taichi_sph"
TIMEOUT_S = 420  # per command: the longest (the channel to steady state at dp = 4 mm) takes about 100 s

# --- the set-up commands of the first block: `A && B && pip install ... && COMMAND` --------------------------
# the parts before COMMAND make the environment this test already runs in (no venv is made, nothing installed)
SETUP = {
    "python3 -m venv .venv": "the environment exists: this test runs in it",
    ". .venv/bin/activate": "the environment exists: this test runs in it",
    "pip install .": "installed: the test imports the package",
    'pip install ".[test]"': "installed: the test runs under pytest; .ci/run makes the same install (checked)",
}
# documented commands that are checked instead of run
CHECKED = {
    "pytest": "the test suite itself (not run inside itself): must be exactly the test command of .ci/run",
}
# documented commands that are not run (docs/studies.md)
SKIP = {
    f"{PREFIX} study STUDY.toml --scheduler tcp://HOST:8786":
        "needs a running Dask scheduler at a real address (a cluster); the study machinery is tested in test_study.py",
}
# placeholders: replaced by a real file in every command that is run
PLACEHOLDERS = {
    "STUDY.toml": "cases/studies/dam_break_integrators.toml",  # a shipped study (only --dry-run reads it here)
}

# --- substitutions: documented command -> options appended to it (the last of an option wins), one reason each
APPEND = {
    # README, set-up: the reference channel to steady state and through its 4 s of averaging (stops when the
    # statistics are complete, 5 min at dp = 2 mm): at dp = 4 mm steady at t = 14.4 s, done at 18.4 s, about
    # 100 s on 1 core
    f"{PREFIX} cases/nichols.toml": ["--dp", "0.004"],
    # README, quick start: the dam break at dx = 0.02 m to t = 0.5 s instead of 1.6 s, 11 frames for the
    # renders, under a minute
    f"{PREFIX} cases/dam_break.toml --dp 0.02": ["--t-end", "0.5"],
    # README, quick start: the Smagorinsky channel averages from 5 s to 9 s: dp = 4 mm and t = 6 s keeps 1 s of
    # averaging (the statistics profiles reads), about 50 s
    f"{PREFIX} cases/nichols_smagorinsky.toml --threads 2 --quiet": ["--dp", "0.004", "--t-end", "6.0"],
    # docs/running.md: the overrides example to t = 0.3 s instead of 1.0 s (it shows the options, not the flow)
    f"{PREFIX} cases/dam_break.toml --dp 0.02 --t-end 1.0 --out runs/db": ["--t-end", "0.3"],
    # docs/running.md: the --overwrite example replaces the quick start's run with one as long
    f"{PREFIX} cases/dam_break.toml --dp 0.02 --wait active --overwrite": ["--t-end", "0.5"],
}
# bench: one 10k configuration on one thread, timed for 0.2 s and 10 steps, one round (a few seconds each)
_BENCH_SMALL = ["--sizes", "10k", "--threads", "1", "--precision", "f32", "--min-seconds", "0.2", "--steps", "10"]
APPEND |= {
    f"{PREFIX} bench": _BENCH_SMALL + ["--repeats", "1"],
    f"{PREFIX} bench --repeats 5": _BENCH_SMALL + ["--repeats", "2"],  # still more than one round: median and range
    f"{PREFIX} bench --min-seconds 10": _BENCH_SMALL + ["--repeats", "1"],  # overrides its --min-seconds 10
    f"{PREFIX} bench --save base.json": _BENCH_SMALL + ["--repeats", "1"],
    # the headline's case at dx = 0.02 m (FILE_EDITS), on one thread of the two shared cores
    f"{PREFIX} bench --headline": ["--threads", "1"],
    f"{PREFIX} bench --headline --integrator verlet --wait passive": ["--threads", "1"],
}
# options an appended list may hold: run commands only a shorter end time or a coarser spacing
RUN_OPTIONS = {"--dp", "--t-end"}
BENCH_OPTIONS = {"--sizes", "--threads", "--precision", "--min-seconds", "--steps", "--repeats"}

# --- the same for commands without such options: documented command -> edits of a file of the scratch copy,
# (path, the whole line to replace (a regex), its replacement); undone after the command -------------------
_COARSE_HEADLINE = ("cases/dam_break.toml", r"spacing = .*", "spacing = 0.02")
_POISEUILLE_STUDY = ("cases/studies/poiseuille_convergence.toml", r"particles\.spacing = \[.*\]",
                     "particles.spacing = [1.0e-4]")
FILE_EDITS = {
    # bench --headline runs cases/dam_break.toml at its dx = 0.01 m to t = 0.5 s (60-80 s on 2 cores; it has no
    # --dp): dx = 0.02 m in the scratch copy's case, about 20 s
    f"{PREFIX} bench --headline": [_COARSE_HEADLINE],
    f"{PREFIX} bench --headline --integrator verlet --wait passive": [_COARSE_HEADLINE],
    # 5 variants x 5 spacings (10 to 40 across, 25 runs): the coarsest spacing (10 across), 5 runs, about
    # 40 s (each run is a fresh process that compiles its kernels)
    f"{PREFIX} study cases/studies/poiseuille_convergence.toml": [_POISEUILLE_STUDY],
    # 4 channel runs at dp = 4 to 1.5 mm, averaged from 6 to 10 s: dp = 6 and 4 mm averaged from 3 s to 3.5 s
    # (enough samples for the channel measure)
    f"{PREFIX} study cases/studies/nichols_resolution.toml --workers 2 --threads 1": [
        ("cases/studies/nichols_resolution.toml", r"particles\.spacing = \[.*\]", "particles.spacing = [0.006, 0.004]"),
        ("cases/studies/nichols_resolution.toml", r'"statistics\.start_time" = .*', '"statistics.start_time" = 3.0'),
        ("cases/studies/nichols_resolution.toml", r'"time\.end" = .*', '"time.end" = 3.5'),
    ],
}
# a documented command -> its documented exit status where that is not 0 (none today)
EXIT_STATUS: dict[str, int] = {}
# files a command must have written (relative to the scratch folder)
WRITES = {
    f"{PREFIX} profiles runs/nichols runs/nichols_smagorinsky --out runs/profiles":
        ["runs/profiles/checks.csv", "runs/profiles/nichols_profiles.csv", "runs/profiles/nichols_smagorinsky_profiles.csv"],
    f"{PREFIX} render runs/dam_break --field speed": ["runs/dam_break/speed.mp4"],  # the default --out
    f"{PREFIX} profiles runs/nichols": ["runs/nichols/checks.csv", "runs/nichols/nichols_profiles.csv"],  # default --out
    f"{PREFIX} cases/poiseuille.toml --restart runs/poiseuille/run.h5 --out runs/poiseuille_3s --t-end 3.0":
        ["runs/poiseuille_3s/run.h5"],
}


def documents() -> list[Path]:
    """The README first, then the docs in name order: the order their commands run in."""
    return [README] + sorted(DOCS.glob("*.md"))


def bash_commands(text: str, name: str = "README") -> list[str]:
    """Every command line of the ```bash blocks of a Markdown text, in order, without its trailing comment."""
    commands = []
    for block in re.findall(r"^```bash\n(.*?)^```", text, flags=re.S | re.M):
        pending = ""
        for line in block.splitlines():
            line = pending + line.strip()
            pending = ""
            if line.endswith("\\"):
                pending = line[:-1] + " "
                continue
            line = re.sub(r"(^|\s+)#.*$", "", line).strip()
            if line:
                commands.append(line)
        assert not pending, f"{name}: a bash block ends in a continued line: {pending!r}"
    return commands


def readme_commands(text: str) -> list[str]:
    return bash_commands(text, "README")


def documented_commands() -> list[tuple[str, str]]:
    """(document, command) for every command of the README and the docs, in the order they run."""
    return [(path.relative_to(ROOT).as_posix(), command)
            for path in documents() for command in bash_commands(path.read_text(), path.name)]


def without_setup(command: str) -> str:
    """The command of a line `A && B && ... && COMMAND` whose parts before COMMAND are set-up (SETUP)."""
    parts = [p.strip() for p in command.split("&&")]
    while len(parts) > 1 and parts[0] in SETUP:
        parts.pop(0)
    assert len(parts) == 1 and parts[0] not in SETUP, f"command with an unknown set-up part: {command!r}"
    return parts[0]


def plan(commands: list[str]) -> list[tuple[str, str, list[str] | None]]:
    """(documented command, what the test does: 'run', 'check' or 'skip', argv or None) for every command."""
    steps = []
    for command in commands:
        command = without_setup(command)
        if command in CHECKED:
            steps.append((command, "check", None))
            continue
        if command in SKIP:
            steps.append((command, "skip", None))
            continue
        assert command.startswith(PREFIX + " "), f"command neither run nor skipped: {command!r}"
        argv = shlex.split(command)
        argv = [PLACEHOLDERS.get(a, a) for a in argv]
        leftover = [a for a in argv if re.search(r"\b(STUDY|HOST|RUN)\b", a)]
        assert not leftover, f"command with an unhandled placeholder {leftover}: {command!r}"
        extra = APPEND.get(command, [])
        allowed = BENCH_OPTIONS if argv[3:4] == ["bench"] else RUN_OPTIONS
        assert {a for a in extra if a.startswith("--")} <= allowed, f"substitution beyond {sorted(allowed)}: {command!r}"
        steps.append((command, "run", [sys.executable] + argv[1:] + extra))
    return steps


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("readme")
    shutil.copytree(ROOT / "cases", root / "cases")
    (root / "media").mkdir()
    shutil.copy2(ROOT / "media" / "make_media.sh", root / "media" / "make_media.sh")
    # bench --headline compares its surge front with this table, read from the working directory
    (root / "tests" / "data").mkdir(parents=True)
    shutil.copy2(ROOT / "tests" / "data" / "martin_moyce_1952.csv", root / "tests" / "data")
    # bench reads its targets from the working directory too (without them it prints no verdicts)
    targets = ROOT / "benchmarks" / "targets.toml"
    if targets.exists():
        (root / "benchmarks").mkdir()
        shutil.copy2(targets, root / "benchmarks")
    return root


def _edit(root: Path, edits) -> dict[Path, str]:
    saved = {}
    for rel, pattern, replacement in edits:
        path = root / rel
        text = path.read_text()
        saved.setdefault(path, text)
        new, n = re.subn(rf"^{pattern}$", replacement, text, flags=re.M)
        assert n == 1, f"{rel}: expected one line matching {pattern!r}, found {n}"
        path.write_text(new)
    return saved


def test_the_tables_match_the_documents():
    commands = [c for _, c in documented_commands()]
    steps = plan(commands)
    run = {c for c, how, _ in steps}
    for table in (APPEND, FILE_EDITS, EXIT_STATUS, WRITES, SKIP, CHECKED):
        stale = set(table) - run
        assert not stale, f"entries for commands the README and docs no longer have: {sorted(stale)}"
    for placeholder in PLACEHOLDERS:
        assert any(placeholder in c for c in commands), f"placeholder {placeholder!r} no longer documented"
    # the skip list stays tiny and every skip says why
    assert len(SKIP) <= 1 and all(SKIP.values())
    # no documented command writes into the tracked media/ folder (media/make_media.sh is the one that does)
    for command, how, argv in steps:
        assert not any(a.startswith("media") for a in (argv or [])), f"writes into media/: {command!r}"
    # the set-up commands are the README's: a doc does not install anything
    for document, command in documented_commands():
        assert document == "README.md" or "&&" not in command, f"{document}: a set-up command: {command!r}"


def test_the_test_command_is_the_ci_one():
    """The README's `pip install ".[test]" && pytest` is what .ci/run installs and runs."""
    line = next(c for c in readme_commands(README.read_text()) if c.endswith("&& pytest"))
    install = [p.strip() for p in line.split("&&")][-2]
    ci = [ln.strip() for ln in CI.read_text().splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    assert install in ci, f".ci/run does not run {install!r}"
    assert ci[-1] == "pytest", f".ci/run's test command is {ci[-1]!r}, the README's is 'pytest'"
    assert ci.index(install) < ci.index("pytest")


def test_make_media_is_a_valid_script():
    script = ROOT / "media" / "make_media.sh"
    assert subprocess.run(["bash", "-n", str(script)]).returncode == 0
    # it runs from the repository root and writes media/ with explicit --out (the defaults go under runs/)
    text = script.read_text()
    assert 'cd "$(dirname "$0")/.."' in text and "--out media/" in text


def test_every_documented_command_runs(scratch):
    where = {without_setup(c): d for d, c in reversed(documented_commands())}  # a command's first document
    steps = plan([c for _, c in documented_commands()])
    results, failures = [], []
    start = time.perf_counter()
    for command, how, argv in steps:
        if how != "run":
            results.append((command, how, None, 0.0, ""))
            continue
        saved = _edit(scratch, FILE_EDITS.get(command, []))
        t0 = time.perf_counter()
        try:
            done = subprocess.run(argv, cwd=scratch, capture_output=True, text=True, timeout=TIMEOUT_S)
            rc, tail = done.returncode, (done.stderr.strip() or done.stdout.strip()).splitlines()[-3:]
        except subprocess.TimeoutExpired:
            rc, tail = None, [f"timed out after {TIMEOUT_S} s"]
        finally:
            for path, text in saved.items():
                path.write_text(text)
        seconds = time.perf_counter() - t0
        ran = shlex.join(["python"] + argv[1:])
        results.append((command, how, rc, seconds, "" if ran == command else f"  [run as: {ran}]"))
        expected = EXIT_STATUS.get(command, 0)
        missing = [f for f in WRITES.get(command, []) if not (scratch / f).exists()]
        if rc != expected or missing:
            failures.append(f"{where[command]}: {command!r} (run as {shlex.join(argv[1:])}): exit {rc}, expected {expected}"
                            + (f"; did not write {missing}" if missing else "") + "\n    " + "\n    ".join(tail))
    total = time.perf_counter() - start
    print(f"\ndocumented commands ({total:.0f} s):")
    for command, how, rc, seconds, ran in results:
        why = f"  ({SKIP.get(command) or CHECKED.get(command)})" if how != "run" else ran
        print(f"  {where[command]:22s} {how:5s} {'' if rc is None else rc:>3} {seconds:6.1f} s  {command}{why}")
    # nothing but make_media.sh wrote media/
    assert sorted(p.name for p in (scratch / "media").iterdir()) == ["make_media.sh"]
    assert not failures, "documented commands that failed:\n" + "\n".join(failures)

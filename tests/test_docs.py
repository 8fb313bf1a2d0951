"""The README and docs/ stay what they promise: a short README for users whose set-up block CI depends on, a
generated key reference that matches the code, links and pictures that resolve, and documentation rather
than a log (no release talk, no commit hashes). The commands of their ```bash blocks are run by the slow
tests/test_readme.py."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
DOCUMENTS = [README] + sorted(DOCS.glob("*.md"))
README_LIMIT = 12 * 1024  # bytes: the README is a user's first page, not the documentation
SETUP_COMMANDS = [  # .ci/run and tests/test_readme.py read these two lines; keep them as they are
    "python3 -m venv .venv && . .venv/bin/activate && pip install . && python -m taichi_sph cases/nichols.toml",
    'python3 -m venv .venv && . .venv/bin/activate && pip install ".[test]" && pytest',
]
# words of a measurement log, and a commit hash: 7 to 40 hex digits with at least one letter and one digit
# (so neither a plain number nor a word such as "defaced" counts)
LOG_WORDS = ("this release", "slow day")
COMMIT_HASH = re.compile(r"(?<![0-9A-Za-z])(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{7,40}(?![0-9A-Za-z])")


def _ids(paths):
    return [p.relative_to(ROOT).as_posix() for p in paths]


def _prose(text: str) -> str:
    """The text without fenced code blocks and inline code (brackets there are TOML or indices, not links)."""
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    return re.sub(r"`[^`\n]*`", "", text)


def _links(text: str) -> list[str]:
    """Targets of the Markdown links and images, and of HTML src/href attributes."""
    prose = _prose(text)
    return re.findall(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)", prose) + \
        re.findall(r"(?:src|href)=\"([^\"]+)\"", prose)


def _anchors(path: Path) -> set[str]:
    """GitHub's anchors of the headings of a Markdown file (lower case, punctuation dropped, spaces to hyphens,
    repeats numbered)."""
    seen: dict[str, int] = {}
    out = set()
    text = re.sub(r"^```.*?^```", "", path.read_text(), flags=re.S | re.M)
    for heading in re.findall(r"^#{1,6}\s+(.+?)\s*#*\s*$", text, flags=re.M):
        slug = re.sub(r"[^\w\- ]", "", heading.replace("`", "").lower()).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def test_keys_reference_is_generated():
    """docs/keys.md is exactly the output of `python -m taichi_sph keys` (regenerate it with
    `python -m taichi_sph keys > docs/keys.md`)."""
    out = subprocess.run([sys.executable, "-m", "taichi_sph", "keys"], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert (DOCS / "keys.md").read_text() == out.stdout, \
        "docs/keys.md is stale: run python -m taichi_sph keys > docs/keys.md"
    assert out.stdout.count("\n| `") > 50  # a table of every key, not an empty file


@pytest.mark.parametrize("path", DOCUMENTS, ids=_ids(DOCUMENTS))
def test_links_and_pictures_resolve(path):
    broken = []
    for target in _links(path.read_text()):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):  # https:, mailto:, ...: not checked here
            continue
        file, _, anchor = target.partition("#")
        resolved = (path.parent / file).resolve() if file else path
        if not resolved.exists():
            broken.append(f"{target} (no file {resolved.relative_to(ROOT) if resolved.is_relative_to(ROOT) else resolved})")
        elif anchor and resolved.suffix == ".md" and anchor not in _anchors(resolved):
            broken.append(f"{target} (no heading #{anchor} in {resolved.name})")
    assert not broken, f"{path.name}: broken links: {broken}"


def test_readme_links_every_document():
    links = {(README.parent / t.partition("#")[0]).resolve() for t in _links(README.read_text())}
    missing = [p.name for p in DOCUMENTS[1:] if p.resolve() not in links]
    assert not missing, f"README.md does not link docs/{missing}"


def test_readme_is_short():
    size = len(README.read_bytes())
    assert size < README_LIMIT, f"README.md is {size:,} bytes, over {README_LIMIT:,}: move detail to docs/"


def test_readme_first_block_is_the_set_up():
    blocks = re.findall(r"^```(\w*)\n(.*?)^```", README.read_text(), flags=re.S | re.M)
    assert blocks, "README.md has no code block"
    language, body = blocks[0]
    assert language == "bash"
    assert body.splitlines() == SETUP_COMMANDS, "README's first code block must be exactly the two set-up commands"


def test_every_documented_command_is_planned():
    """The slow test that runs the ```bash blocks knows every command of them (run, checked or skipped, with
    its substitutions current): checked here in the default suite, without running anything."""
    import test_readme

    test_readme.test_the_tables_match_the_documents()


@pytest.mark.parametrize("path", DOCUMENTS, ids=_ids(DOCUMENTS))
def test_documentation_not_a_log(path):
    text = path.read_text()
    words = [w for w in LOG_WORDS if w in text.lower()]
    assert not words, f"{path.name} reads like a log: {words}"
    hashes = COMMIT_HASH.findall(text)
    assert not hashes, f"{path.name} names commits: {hashes}"


def test_the_checks_catch_what_they_should(tmp_path):
    assert COMMIT_HASH.findall("solver of commit d8af748,") == ["d8af748"]
    assert not COMMIT_HASH.findall("102333 steps, 1e-06 m^2/s, defaced, 0x1f, a1b2c3")
    page = tmp_path / "page.md"
    page.write_text("# Idle cores (`--wait`)\n## Hydrostatic split (channels)\n## Notes\n## Notes\n"
                    "```toml\n# not a heading\n[[variants]]\n```\nsee [x](other.md#a) and `[0](y)`\n")
    assert _anchors(page) == {"idle-cores---wait", "hydrostatic-split-channels", "notes", "notes-1"}
    assert _links(page.read_text()) == ["other.md#a"]

"""Fuzzing the shipped case files: every mutation (wrong types, out-of-range values, deleted keys, unknown
keys, broken text) either loads and assembles cleanly or is refused with one line naming the file and the
key, exit status 2, no traceback and no output folder."""
import dataclasses
import json
import math
import random
import sys

import numpy as np

from helpers import CASES
from taichi_sph.cli import main
from taichi_sph.config import LIST_SECTIONS, SECTIONS, ConfigError, MovieSection, load
from taichi_sph.parameters import derive
from taichi_sph.scenes import build_scene

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

SEED = 5  # with the checks before this test, seed 5 found the crash of an empty fluid_blocks = []
MUTATIONS_PER_CASE = 150  # 6 shipped cases: 900 mutated files
CLI_STARTS = 4            # of the files that load, this many are started through the command line for one step
SCENE_SECTIONS = ("domain", "walls", "fluid_blocks", "fluid", "particles", "gravity", "turbulence", "bed_drag", "log_law",
                  "viscosity")  # the keys the particles and derived parameters depend on
SCHEMA = {name: {f.name: f.metadata for f in dataclasses.fields(cls)} for name, cls in SECTIONS.items()}
SCHEMA["fluid_blocks"] = {f.name: f.metadata for f in dataclasses.fields(LIST_SECTIONS["fluid_blocks"])}
SCHEMA["output.movie"] = {f.name: f.metadata for f in dataclasses.fields(MovieSection)}


# ------------------------------------------------------------------------------ writing TOML back
def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def dump(data: dict) -> str:
    lines = [f"{json.dumps(k)} = {_value(v)}" for k, v in data.items()
             if not isinstance(v, dict) and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v))]

    def table(header, t):
        lines.append(f"\n[{header}]")
        for k, v in t.items():
            if not isinstance(v, dict):
                lines.append(f"{json.dumps(k)} = {_value(v)}")
        for k, v in t.items():
            if isinstance(v, dict):
                table(f"{header}.{json.dumps(k)}", v)

    for k, v in data.items():
        if isinstance(v, dict):
            table(json.dumps(k), v)
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for block in v:
                lines.append(f"\n[[{json.dumps(k)}]]")
                lines.extend(f"{json.dumps(bk)} = {_value(bv)}" for bk, bv in block.items())
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------- mutations
ODD_VALUES = ["", "bogus", "auto", "NO_SLIP", 0, -1, 7, 2 ** 40, 0.0, -0.0, -1.5, 1e-12, 1e12, 1e308,
              float("inf"), float("-inf"), float("nan"), True, False, [], [1.0], [1.0, "x"], [[1.0, 2.0]],
              [0.0, 0.0], [1.0, 2.0, 3.0], ["x"], ["x", "x"], ["q"], {"a": 1}]


def _edge_values(meta: dict, current):
    """Values of the right type at and beyond the declared limits (and a few plausible ones)."""
    kind, lo, hi = meta["kind"], meta["lo"], meta["hi"]
    if kind in ("float", "float?", "float|auto"):
        out = [0.0, -1.0, 1e-9, 1e9, float("nan"), float("inf")]
        if lo is not None:
            out += [lo, lo - 1e-3, lo + 1e-3]
        if hi is not None:
            out += [hi, hi + 1e-3]
        if isinstance(current, float):
            out += [current * 10, current * 0.1, -current]
        return out
    if kind == "int":
        return [0, -1, 1, 2, 3, 1000]
    if kind == "str":
        return list(meta["choices"]) + ["", "bogus", "a/b", "..", "x" * 300]
    if kind == "bool":
        return [True, False]
    if kind in ("vector", "vector?"):
        base = current if isinstance(current, list) and current else [1.0, 1.0]
        return [base[::-1], [2 * v for v in base], [-v for v in base], [0.0, 0.0], [v + 1e-3 for v in base],
                [0.5 * v for v in base], [1e-9, 1e-9], base + [0.0], base[:1]]
    if kind == "strlist":
        return [[], list(meta["choices"]), list(meta["choices"][:1]) * 2, ["q"], list(meta["choices"][::-1])]
    if kind == "points?":  # a polyline: plausible, reversed, too short, out of the domain, not pairs
        return [[[0.0, 0.0], [10.0, 0.0]], [[10.0, 0.0], [0.0, 0.0]], [[0.0, 0.0]], [[-1e9, 1e9], [1e9, -1e9]],
                [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]], [[0.0, float("nan")], [1.0, 0.0]], []]
    raise ValueError(f"no edge values for the key kind {kind!r}: add them here")


def _tables(data: dict):
    """(schema name, table) for every table of a case: sections, fluid blocks, the movie table."""
    for name, t in data.items():
        if isinstance(t, dict):
            yield name, t
            if name == "output" and isinstance(t.get("movie"), dict):
                yield "output.movie", t["movie"]
        elif name == "fluid_blocks" and isinstance(t, list):
            for block in t:
                if isinstance(block, dict):
                    yield "fluid_blocks", block


def mutate(data: dict, rng: random.Random) -> str:
    """Change ``data`` in place by one random mutation; returns what was done."""
    op = rng.choice(["type", "range", "range", "set", "set", "delete", "unknown"])
    tables = list(_tables(data))
    if op == "type" and rng.random() < 0.1:  # a whole section or the fluid blocks replaced by a value
        section = rng.choice(sorted(data))
        data[section] = rng.choice(ODD_VALUES)
        return f"type [{section}] = {data[section]!r}"
    if op in ("type", "range") and tables:
        name, t = rng.choice(tables)
        if not t:
            return "nothing"
        k = rng.choice(sorted(t))
        meta = SCHEMA.get(name, {}).get(k)
        t[k] = rng.choice(ODD_VALUES if op == "type" or meta is None else _edge_values(meta, t[k]))
        return f"{op} {name}.{k} = {t[k]!r}"
    if op == "set":  # a declared key, present or not, to a value of its own type
        name = rng.choice(sorted(SCHEMA))
        k = rng.choice(sorted(SCHEMA[name]))
        if name == "fluid_blocks":
            target = rng.choice(data["fluid_blocks"]) if isinstance(data.get("fluid_blocks"), list) and data["fluid_blocks"] else None
        elif name == "output.movie":
            out = data.setdefault("output", {})
            target = out.setdefault("movie", {}) if isinstance(out, dict) else None
        else:
            target = data.setdefault(name, {})
        if not isinstance(target, dict):
            return "nothing"
        target[k] = rng.choice(_edge_values(SCHEMA[name][k], target.get(k)))
        return f"set {name}.{k} = {target[k]!r}"
    if op == "delete":
        if rng.random() < 0.15:
            section = rng.choice(sorted(data))
            del data[section]
            return f"delete [{section}]"
        if not tables:
            return "nothing"
        name, t = rng.choice(tables)
        if not t:
            return "nothing"
        k = rng.choice(sorted(t))
        del t[k]
        return f"delete {name}.{k}"
    # unknown keys and sections
    if rng.random() < 0.3 or not tables:
        data["extra_section"] = {"x": 1}
        return "unknown section"
    name, t = rng.choice(tables)
    t[rng.choice(["spacingg", "Spacing", "end_time", "typo", "x_mid"])] = rng.choice(ODD_VALUES)
    return f"unknown key in {name}"


def break_text(text: str, rng: random.Random) -> tuple[str, str]:
    """Text-level damage: a truncated file, a lost bracket or quote, a duplicated line."""
    lines = text.splitlines()
    how = rng.choice(["truncate", "bracket", "duplicate"])
    if how == "truncate":
        return text[: rng.randrange(1, len(text))], how
    if how == "bracket":
        i = rng.choice([i for i, s in enumerate(lines) if s.startswith("[")])
        lines[i] = lines[i].replace("]", "", 1)
        return "\n".join(lines), how
    i = rng.choice([i for i, s in enumerate(lines) if "=" in s and not s.startswith("#")])
    return "\n".join(lines[: i + 1] + [lines[i]] + lines[i + 1:]), how


def fluid_particle_estimate(config) -> int:
    dp = config.particles.spacing
    return sum(math.prod(int((hi - lo) / dp) for lo, hi in zip(b.lower, b.upper)) for b in config.fluid_blocks)


# ------------------------------------------------------------------------------------------ test
def test_mutated_case_files_never_crash(tmp_path, capsys):
    rng = random.Random(SEED)
    loaded, refused, started, scenes = [], 0, 0, set()
    for case in sorted(CASES.glob("*.toml")):
        original = case.read_text()
        for n in range(MUTATIONS_PER_CASE):
            if n % 10 == 9:
                text, what = break_text(original, rng)
            else:
                data = tomllib.loads(original)
                what = "; ".join(mutate(data, rng) for _ in range(rng.choice([1, 1, 2, 3])))
                text = dump(data)
            path = tmp_path / f"{case.stem}_{n:02d}.toml"
            path.write_text(text)
            out = tmp_path / f"out_{case.stem}_{n:02d}"
            label = f"{path.name} ({what})"
            try:
                config = load(path, {"output.directory": str(out)})
            except ConfigError as exc:
                refused += 1
                message = str(exc)
                assert "\n" not in message and message.startswith(f"{path}: "), label + ": " + message
                assert exc.key or "not valid TOML" in message, label + ": names no key: " + message
                assert main([str(path), "--out", str(out)]) == 2, label
                captured = capsys.readouterr()
                err = captured.err.strip()
                assert len(err.splitlines()) == 1 and err == f"error: {message}", label + ": " + err
                assert "Traceback" not in captured.out + captured.err and not out.exists(), label
                continue
            # a case that loads: its parameters and particles are built without error (numpy only; once per
            # distinct scene, the channel's equilibrium profile takes a second)
            scene_key = json.dumps({k: v for k, v in config.resolved_dict().items() if k in SCENE_SECTIONS}, sort_keys=True)
            if fluid_particle_estimate(config) > 200_000:
                continue
            if scene_key not in scenes:
                scenes.add(scene_key)
                derived = derive(config)
                scene = build_scene(config, derived)
                assert scene.n_fluid > 0 and math.isfinite(scene.mass) and scene.mass > 0, label
                assert all(map(math.isfinite, (derived.c0, derived.B, derived.h))), label
                assert np.isfinite(scene.velocity).all() and np.isfinite(scene.density).all(), label
            loaded.append((path, out, config, label))
    assert refused >= 500 and len(loaded) >= 100 and len(scenes) >= 50, (refused, len(loaded), len(scenes))

    # a sample of the cases that load is started through the command line and takes a step
    sample = [item for item in loaded if item[2].numerics.precision == "f64"  # f32 would re-initialise Taichi
              and fluid_particle_estimate(item[2]) <= 3000 and item[2].output.interval >= 1e-6]
    for path, out, config, label in random.Random(SEED).sample(sample, min(CLI_STARTS, len(sample))):
        code = main([str(path), "--out", str(out), "--t-end", "1e-5", "--quiet"])
        captured = capsys.readouterr()
        assert "Traceback" not in captured.out + captured.err, label
        if code == 1:  # a run the guardrails stop in its first step is a clean start too
            assert len(captured.err.strip().splitlines()) == 1 and "error: unstable:" in captured.err, label
        elif code == 2:  # refused by a check that needs the scene (particles.capacity against its particles)
            err = captured.err.strip()
            assert len(err.splitlines()) == 1 and err.startswith(f"error: {path}: "), label + ": " + err
            assert not out.exists(), label
        else:
            assert code == 0 and (out / "run.h5").exists(), label + captured.err
        started += 1
    assert started == min(CLI_STARTS, len(sample)) >= 3

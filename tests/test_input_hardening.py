"""The YAML input boundary holds against hostile files: not UTF-8, too large, too deep, alias bombs, duplicate
keys, numbers beyond a float, out-of-range quantities. Each is one line naming the file and what is allowed
(exit code 2 from the CLI, no traceback); a seeded mutation fuzzer of the shipped files finds nothing else."""

from __future__ import annotations

import random
import shutil
import time
from collections.abc import Callable
from pathlib import Path

import pytest
import yaml
from conftest import assert_usage_error, run_cli

from csm_pipeline.config import MAX_YAML_BYTES, MAX_YAML_DEPTH, StrictLoader
from csm_pipeline.errors import MAX_EXCERPT_CHARS, ConfigError, CsmPipelineError, excerpt
from csm_pipeline.robots.description import read_robot_yaml, resolve_robot
from csm_pipeline.shipped import shipped_dir
from csm_pipeline.tasks import load_task

GOOD = """\
robot: ur5
title: hardening
tool: {frame: tool0, p_FT: [0.0, 0.0, 0.15]}
part: {name: peg, mass_kg: 0.5, inertia_kgm2: [1.0e-4, 1.0e-4, 5.0e-5, 0, 0, 0], p_TP: [0, 0, 0.03]}
steps:
  - {type: move, kind: gross, tolerance_mm: 2.0, target: {p_WT: [0.45, 0.25, 0.15], rpy_deg: [180, 0, -90]}}
  - {type: grasp}
  - {type: move, kind: gross, tolerance_mm: 2.0, target: home}
"""
MAX_MESSAGE_CHARS = 500


def _laughs(levels: int, width: int) -> str:
    """A flow list of anchored lists, each ``width`` aliases of the one before: ``width ** levels`` leaves."""
    lists = [f"&l0 [{', '.join(['lol'] * width)}]"]
    lists += [f"&l{k} [{', '.join([f'*l{k - 1}'] * width)}]" for k in range(1, levels + 1)]
    return f"[{', '.join(lists)}]"


def _nested(depth: int) -> str:
    return "[" * depth + "]" * depth


def _replace(old: str, new: str) -> Callable[[str], str]:
    def change(text: str) -> str:
        assert old in text
        return text.replace(old, new, 1)

    return change


# (what is wrong, how GOOD becomes the bad file, fragments the one-line message must contain)
BAD_TASKS: list[tuple[str, Callable[[str], str | bytes], tuple[str, ...]]] = [
    (
        "not UTF-8",
        lambda t: t.replace("hardening", "hard\xffening").encode("latin-1"),
        ("not UTF-8", "0xff", f"offset {GOOD.index('hardening') + 4}"),
    ),
    ("UTF-16", lambda t: t.encode("utf-16"), ("not UTF-8", "offset 0")),
    ("too large", lambda t: t + "#" * MAX_YAML_BYTES + "\n", ("larger than 1 MiB",)),
    ("deep lists", _replace("title: hardening", f"title: {'[' * 10_000}"), ("line 2", "nesting deeper than 32")),
    (
        "deep mappings",
        _replace("title: hardening", "title: " + "{a: " * 40 + "1" + "}" * 40),
        ("line 2", "nesting deeper than 32"),
    ),
    ("just too deep", _replace("title: hardening", f"title: {_nested(MAX_YAML_DEPTH)}"), ("nesting deeper",)),
    ("duplicate top-level key", lambda t: t + "steps: [{type: grasp}]\n", ("line 9", "duplicate key 'steps'")),
    (
        "duplicate step key",
        _replace("{type: grasp}", "{type: grasp, type: release}"),
        ("line 7", "duplicate key 'type'"),
    ),
    ("alias bomb", _replace("title: hardening", f"title: {_laughs(9, 9)}"), ("line 2", "too many aliases")),
    ("wide alias bomb", _replace("title: hardening", f"title: {_laughs(40, 2)}"), ("line 2", "too many aliases")),
    ("recursive alias", _replace("title: hardening", "title: &x [a, *x]"), ("line 2", "recursive")),
    (
        "python object tag",
        _replace("title: hardening", "title: !!python/object/apply:os.system [touch pwned]"),
        ("line 2", "could not determine a constructor"),
    ),
    ("invalid date", _replace("title: hardening", "title: 2001-13-45"), ("line 2", "not a valid timestamp")),
    ("over-long integer", _replace("mass_kg: 0.5", f"mass_kg: 1{'0' * 5000}"), ("line 4", "integer of 5001")),
    (
        "integer beyond a float",
        _replace("mass_kg: 0.5", f"mass_kg: 1{'0' * 400}"),
        ("part.mass_kg", "magnitude at most 1.798e+308"),
    ),
    ("float beyond a float", _replace("mass_kg: 0.5", "mass_kg: 1e400"), ("part.mass_kg", "inf", "finite")),
    (".inf", _replace("tolerance_mm: 2.0", "tolerance_mm: .inf"), ("steps[0].tolerance_mm", "finite")),
    (".nan", _replace("mass_kg: 0.5", "mass_kg: .nan"), ("part.mass_kg", "finite")),
    ("quoted number", _replace("mass_kg: 0.5", "mass_kg: '0.5'"), ("part.mass_kg", "not a string", "unquoted")),
    ("non-string key", lambda t: t + "1: one\n", ("<top level> = 1", "field names must be strings")),
    ("mixed key types", lambda t: t + "1: one\nz: zed\n", ("field names must be strings",)),
    ("field name with a newline", lambda t: t + '"a\\nb": 1\n', ("a\\nb = 1", "unknown field")),
    ("huge unknown field name", lambda t: t + f"? {'k' * 100_000}\n: 1\n", ("unknown field",)),
    ("robot path over-long", _replace("robot: ur5", f"robot: {'a' * 5000}.urdf"), ("robot", "at most 1024")),
    ("robot path name too long", _replace("robot: ur5", f"robot: {'a' * 300}.urdf"), ("robot", "too long")),
    ("robot path with a newline", _replace("robot: ur5", 'robot: "a\\nb.urdf"'), ("robot", "one-line path")),
    (
        "far target",
        _replace("p_WT: [0.45, 0.25, 0.15]", "p_WT: [45, 0.25, 0.15]"),
        ("steps[0].target.p_WT", "within 10 m"),
    ),
    ("far tool point", _replace("p_FT: [0.0, 0.0, 0.15]", "p_FT: [0.0, 0.0, 15]"), ("tool.p_FT", "within 10 m")),
    ("far centre of mass", _replace("p_TP: [0, 0, 0.03]", "p_TP: [1e300, 1e300, 0]"), ("part.p_TP", "within 10 m")),
    (
        "angle out of range",
        _replace("rpy_deg: [180, 0, -90]", "rpy_deg: [180, 0, -9e9]"),
        ("steps[0].target.rpy_deg[2]", "[-360, 360] deg"),
    ),
    ("mass above range", _replace("mass_kg: 0.5", "mass_kg: 5e3"), ("part.mass_kg", "5000.0", "(0, 1000] kg")),
    ("zero mass", _replace("mass_kg: 0.5", "mass_kg: 0"), ("part.mass_kg", "> 0")),
    (
        "inertia above range",
        _replace("[1.0e-4, 1.0e-4, 5.0e-5", "[1e308, 1e308, 1e308"),
        ("part.inertia_kgm2[0]", "[-1000, 1000] kg m^2"),
    ),
    (
        "negative moment",
        _replace("[1.0e-4, 1.0e-4, 5.0e-5", "[-1.0e-4, 1.0e-4, 5.0e-5"),
        ("part.inertia_kgm2", "principal moments >= 0"),
    ),
    (
        "triangle inequality",
        _replace("[1.0e-4, 1.0e-4, 5.0e-5", "[1.0e-4, 1.0e-4, 5.0e-3"),
        ("part.inertia_kgm2", "at most the sum of the other two"),
    ),
]


def _write(folder: Path, content: str | bytes, name: str = "task.yaml") -> Path:
    path = folder / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    return path


def _assert_one_line(error: CsmPipelineError, *fragments: str) -> None:
    message = str(error)
    assert "\n" not in message and len(message) < MAX_MESSAGE_CHARS, message[:2000]
    for fragment in fragments:
        assert fragment in message, (fragment, message)


def test_the_good_task_loads(tmp_path):
    task = load_task(_write(tmp_path, GOOD))
    assert task.title == "hardening" and task.part is not None and task.part.mass_kg == 0.5


@pytest.mark.parametrize("what, change, fragments", BAD_TASKS, ids=[b[0] for b in BAD_TASKS])
def test_bad_task_file_is_one_bounded_line(tmp_path, monkeypatch, what, change, fragments):
    monkeypatch.chdir(tmp_path)  # where a !!python/object/apply:os.system [touch pwned] would write
    path = _write(tmp_path, change(GOOD))
    started = time.perf_counter()
    with pytest.raises(CsmPipelineError) as info:
        load_task(path)
    assert time.perf_counter() - started < 10.0
    _assert_one_line(info.value, str(path), *fragments)
    assert not (tmp_path / "pwned").exists()


def test_a_nesting_at_the_limit_loads(tmp_path):
    """Exactly MAX_YAML_DEPTH levels (the top mapping and ``limits`` are two) is allowed: the loader reads it
    and the field check refuses it; "just too deep" above is one level more."""
    text = GOOD.replace("title: hardening", f"limits: {{velocity_limits: {_nested(MAX_YAML_DEPTH - 2)}}}")
    with pytest.raises(ConfigError) as info:
        load_task(_write(tmp_path, text))
    assert info.value.field == "limits.velocity_limits[0]"


def test_a_few_small_aliases_are_allowed(tmp_path):
    text = GOOD.replace(
        "rpy_deg: [180, 0, -90]}}\n  - {type: grasp}",
        "rpy_deg: &down [180, 0, -90]}}\n  - {type: move, kind: gross, tolerance_mm: 2.0, "
        "target: {p_WT: [0.45, 0.2, 0.15], rpy_deg: *down}}\n  - {type: grasp}",
    )
    task = load_task(_write(tmp_path, text))
    assert task.steps[0].target.rpy_deg == task.steps[1].target.rpy_deg == (180.0, 0.0, -90.0)


@pytest.mark.parametrize(
    "text, value",
    [
        ("6e-1", 0.6),
        ("2e-1", 0.2),
        ("1e3", 1000.0),
        ("+1E+2", 100.0),
        ("5.", 5.0),
        ("-.5", -0.5),
        ("1.0e-3", 1e-3),
        ("12", 12),
        ("-7", -7),
        ("0x10", 16),
        ("1_000", 1000),
        ("peg", "peg"),
        ("e3", "e3"),
        ("1e", "1e"),
        ("2e-1x", "2e-1x"),
        ("'1e3'", "1e3"),
        ("1.2.3", "1.2.3"),
    ],
)
def test_yaml_1_2_floats_are_numbers_ints_stay_ints_names_stay_strings(text, value):
    read = yaml.load(f"v: {text}", Loader=StrictLoader)["v"]  # noqa: S506 - a SafeLoader
    assert read == value and type(read) is type(value)


def test_exponent_forms_load_as_task_quantities(tmp_path):
    task = load_task(
        _write(
            tmp_path, GOOD.replace("mass_kg: 0.5", "mass_kg: 5e-1").replace("tolerance_mm: 2.0", "tolerance_mm: 2e0", 1)
        )
    )
    assert task.part.mass_kg == 0.5 and task.steps[0].tolerance_mm == 2.0


def test_error_excerpts_are_bounded_on_shared_and_cyclic_values():
    laughs: list = ["lol"] * 9
    for _ in range(12):  # 9 ** 13 leaves if expanded
        laughs = [laughs] * 9
    cyclic: list = []
    cyclic.append(cyclic)
    started = time.perf_counter()
    for value in (laughs, cyclic, "x" * 10**7, {k: k for k in range(10**5)}, 10**400):
        assert len(excerpt(value)) <= MAX_EXCERPT_CHARS
        error = ConfigError("f.yaml", "k" * 10_000, value, "must be a number")
        assert "\n" not in str(error) and len(str(error)) < 250
        assert error.value is value  # the attribute keeps the value whole
    assert time.perf_counter() - started < 1.0
    assert excerpt("fast") == "'fast'" and excerpt(1e5) == "100000.0" and excerpt([0.5, 1]) == "[0.5, 1]"


@pytest.fixture
def robot_folder(tmp_path) -> Path:
    """A copy of the shipped Stanford arm folder (robot.yaml next to its URDF)."""
    folder = tmp_path / "arm"
    shutil.copytree(shipped_dir("robots") / "stanford_arm", folder)
    return folder


ROBOT_TEXT = (Path(__file__).parents[1] / "robots" / "stanford_arm" / "robot.yaml").read_text()
BAD_ROBOTS: list[tuple[str, Callable[[str], str | bytes], tuple[str, ...]]] = [
    ("not UTF-8", lambda t: b"\xfe" + t.encode(), ("not UTF-8", "offset 0")),
    ("too large", lambda t: t + "#" * MAX_YAML_BYTES, ("larger than",)),
    ("deep", lambda t: t + f"x: {'[' * 10_000}\n", ("nesting deeper than 32",)),
    ("duplicate key", lambda t: t + "tool_frame: hand\n", ("duplicate key 'tool_frame'",)),
    (
        "alias bomb",
        lambda t: t.replace("title: Stanford (Scheinman) arm", f"title: {_laughs(9, 9)}"),
        ("too many aliases",),
    ),
    (
        "integer beyond a float",
        lambda t: t.replace("-9.81]", f"-9{'0' * 400}]"),
        ("gravity_mps2[2]", "magnitude at most"),
    ),
    ("gravity in mm/s²", lambda t: t.replace("-9.81]", "-9810]"), ("gravity_mps2", "-9810", "at most 100 m/s²")),
    (
        "model path with a newline",
        lambda t: t.replace("model: stanford_arm.urdf", 'model: "a\\nb.urdf"'),
        ("model", "one-line path"),
    ),
    ("model name too long", lambda t: t.replace("model: stanford_arm.urdf", f"model: {'m' * 300}.urdf"), ("too long",)),
]


def test_the_copied_robot_loads(robot_folder):
    assert read_robot_yaml(robot_folder / "robot.yaml").name == "stanford_arm"


@pytest.mark.parametrize("what, change, fragments", BAD_ROBOTS, ids=[b[0] for b in BAD_ROBOTS])
def test_bad_robot_yaml_is_one_bounded_line(robot_folder, what, change, fragments):
    path = _write(robot_folder, change(ROBOT_TEXT), "robot.yaml")
    with pytest.raises(CsmPipelineError) as info:
        resolve_robot(path)
    _assert_one_line(info.value, *fragments)


CLI_CASES = ["not UTF-8", "deep lists", "alias bomb", "integer beyond a float"]


@pytest.mark.parametrize("what", CLI_CASES)
def test_cli_plan_refuses_a_hostile_task_in_one_line(tmp_path, what):
    change, fragments = next((c, f) for w, c, f in BAD_TASKS if w == what)
    path = _write(tmp_path, change(GOOD))
    result = run_cli("plan", str(path), timeout_s=120.0)
    assert_usage_error(result, str(path), *fragments)
    assert result.stderr.startswith("error:") and len(result.stderr) < MAX_MESSAGE_CHARS


def test_cli_robots_refuses_a_duplicate_key_in_one_line(robot_folder):
    path = _write(robot_folder, ROBOT_TEXT + "name: other\n", "robot.yaml")
    result = run_cli("robots", str(path), timeout_s=120.0)
    assert_usage_error(result, str(path), "duplicate key 'name'")
    assert result.stderr.startswith("error:")


# ---- seeded mutation fuzzing of the shipped files -----------------------------------------------------------

_SYNTAX = [
    "[",
    "]",
    "{",
    "}",
    ":",
    ": ",
    "- ",
    ",",
    "&a ",
    "*a",
    "!!",
    "!!python/object:os.system ",
    "'",
    '"',
    "\t",
    "\n",
    "#",
    "? ",
    "|",
    ">",
    "%",
    "@",
    "`",
    "\\",
    "<<: ",
    "1e400",
    "0x",
    ".inf",
    "~",
    "\x00",
    "\xff",
]


def _body_start(data: bytes) -> int:
    """The offset of the first line that is not a comment."""
    offset = 0
    for line in data.splitlines(keepends=True):
        if not line.startswith(b"#"):
            return offset
        offset += len(line)
    return 0


def _mutate(data: bytes, rng: random.Random) -> bytes:
    """One to three of: a byte set (printable ASCII or any), a YAML syntax fragment inserted, a line repeated
    elsewhere (a duplicate key when it is a field), a truncation; placed after the leading comment block."""
    body = _body_start(data)
    for _ in range(rng.randint(1, 3)):
        at = rng.randrange(min(body, len(data)), len(data) + 1)
        operation = rng.choices(("set", "insert", "repeat", "truncate"), weights=(3, 4, 3, 1))[0]
        if operation == "set":
            byte = rng.randrange(256) if rng.random() < 0.25 else rng.randrange(32, 127)
            data = data[:at] + bytes([byte]) + data[at + 1 :]
        elif operation == "insert":
            data = data[:at] + rng.choice(_SYNTAX).encode() + data[at:]
        elif operation == "repeat":
            lines = data.splitlines(keepends=True) or [b""]
            where = rng.randrange(len(lines) + 1)
            data = b"".join(lines[:where] + [rng.choice(lines)] + lines[where:])
        else:
            data = data[:at]
    return data


def _fuzz(load: Callable[[Path], object], original: bytes, path: Path, cases: int, seed: int) -> int:
    """Load ``cases`` mutations of ``original``; each loads or is one short line. Returns how many loaded."""
    rng = random.Random(seed)
    loaded = 0
    for case in range(cases):
        mutated = _mutate(original, rng)
        path.write_bytes(mutated)
        try:
            load(path)
        except CsmPipelineError as exc:
            message = str(exc)
            assert "\n" not in message and len(message) < MAX_MESSAGE_CHARS, (case, mutated[:300], message[:600])
        except Exception as exc:  # noqa: BLE001 - any other exception is the bug this test looks for
            pytest.fail(f"case {case} (seed {seed}): {type(exc).__name__}: {exc!s:.300} for {mutated[:300]!r}")
        else:
            loaded += 1
    return loaded


def test_fuzzed_task_files_load_or_give_one_short_line(tmp_path):
    original = (shipped_dir("tasks") / "assembly_task.yaml").read_bytes()
    started = time.perf_counter()
    loaded = _fuzz(load_task, original, tmp_path / "fuzzed.yaml", cases=300, seed=0)
    assert 0 < loaded < 300  # some mutations are harmless (in a comment), most are not
    assert time.perf_counter() - started < 20.0


def test_fuzzed_robot_yaml_loads_or_gives_one_short_line(robot_folder):
    path = robot_folder / "robot.yaml"
    started = time.perf_counter()
    loaded = _fuzz(resolve_robot, path.read_bytes(), path, cases=200, seed=1)
    assert 0 < loaded < 200
    assert time.perf_counter() - started < 20.0

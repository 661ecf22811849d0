"""Parsers that cannot be made to crash or hang (issue 26): every file and string fpctl reads as TOML.

Each malformed input of the hardening probe, row by row, through every loader that reads it: a scenario
(``--scenario``), a task config (``--config``), settings (``--sac-settings``, a controller's settings file)
and overrides (``--set``, ``--plant-set``, ``--sac-set``); then a property-based search over scenario files
and overrides built from the same shapes. The property: loading returns a valid result or raises an
:class:`~fpctl.errors.FpctlError` of one line, never another exception, and each input is done in time.

``FPCTL_FUZZ_EXAMPLES`` sets the examples of the default fuzz tests; ``pytest -m slow`` runs 2,000 each.
"""

from __future__ import annotations

import json
import os
import signal
import threading
from contextlib import contextmanager
from dataclasses import asdict, fields
from pathlib import Path

import pytest
from _cli import one_line_error
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fpctl import scenario as fpctl_scenario
from fpctl.config import (
    MAX_DEPTH,
    MAX_INT,
    MAX_OVERRIDE_CHARS,
    MAX_TOML_BYTES,
    Config,
    ConfigError,
    describe_fields,
    load_settings,
    split_override,
)
from fpctl.errors import FpctlError
from fpctl.learn.settings import SACSettings, load_sac_settings
from fpctl.scenario import MAX_CHOICES, PLANT_FIELDS, Scenario, load_scenario, plant_overrides


def _one_line(exc: BaseException) -> str:
    """The message of ``exc``, checked to be one line."""
    msg = str(exc)
    assert msg and len(msg.splitlines()) == 1 and "Traceback" not in msg, msg
    return msg


def _loaders() -> dict:
    """Every way a TOML file reaches fpctl: what each option's value goes through."""
    return {"--scenario": load_scenario, "--config": Config.from_toml, "--sac-settings": load_sac_settings,
            "controller settings": lambda p: load_settings(SACSettings, p, "sac")}


def _refused(path: Path, *needles: str, loaders: tuple[str, ...] = ("--scenario", "--config")) -> None:
    """Each loader named refuses ``path`` with one line naming it and holding every needle."""
    for option in loaders:
        with pytest.raises(ConfigError) as exc:
            _loaders()[option](path)
        msg = _one_line(exc.value)
        assert str(path) in msg, (option, msg)
        for n in needles:
            assert n in msg, (option, msg)


def _toml(tmp_path: Path, text: str, name: str = "bad.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# -- files that are not regular files, or too large -------------------------------------


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_a_fifo_is_refused_without_being_opened(tmp_path):
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    done = threading.Event()

    def unblock() -> None:  # were the FIFO opened for reading, this writer would let the test end, and fail
        if not done.wait(10):
            with open(fifo, "w") as fh:
                fh.write("x = 1\n")

    writer = threading.Thread(target=unblock, daemon=True)
    writer.start()
    try:
        _refused(fifo, "not a regular file (a FIFO)", "give a TOML file", loaders=tuple(_loaders()))
    finally:
        done.set()
        writer.join()


def test_a_fifo_swapped_in_after_the_look_is_refused_too(tmp_path, monkeypatch):
    """Between ``stat`` and ``open`` a regular file may become a FIFO: opened without blocking, told by ``fstat``."""
    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs here")
    fifo = tmp_path / "swapped.toml"
    os.mkfifo(fifo)
    regular = _toml(tmp_path, "[wall]\nx = 0.7\n", "regular.toml")
    real_stat = os.stat
    monkeypatch.setattr(os, "stat", lambda p, *a, **k: real_stat(regular if Path(p) == fifo else p, *a, **k))
    with pytest.raises(ConfigError, match=r"swapped\.toml: not a regular file \(a FIFO\)"):
        Config.from_toml(fifo)


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="no /dev/zero here")
def test_dev_zero_is_refused_unread():
    _refused(Path("/dev/zero"), "not a regular file (a character device)", loaders=tuple(_loaders()))


def test_a_file_over_the_size_cap_is_refused_unparsed(tmp_path):
    big = _toml(tmp_path, "# " + "x" * MAX_TOML_BYTES + "\n", "big.toml")
    _refused(big, f"fpctl reads at most {MAX_TOML_BYTES:,} bytes", loaders=tuple(_loaders()))
    at_cap = _toml(tmp_path, "[wall]\nx = 0.7\n" + "#" * (MAX_TOML_BYTES - 16) + "\n", "at_cap.toml")
    assert at_cap.stat().st_size == MAX_TOML_BYTES
    assert load_scenario(at_cap).fields == {"wall.x": 0.7}


# -- numbers past the float range ---------------------------------------------------------


@pytest.mark.parametrize(("text", "needle"), [
    ("[wall]\nx = {uniform = [1, 1e400]}\n", "wall.x: must be finite (m), got inf"),
    (f"[wall]\nx = {10**400}\n", "wall.x: must be a finite number (m), got <an integer of about 401 digits>"),
    (f"[wall]\nx = {{uniform = [0.5, {10**400}]}}\n", "wall.x: must be a finite number"),
    (f"[wall]\nx = {{log_uniform = [{-10**400}, 1]}}\n", "wall.x: log_uniform needs low > 0"),
    (f"[actuator]\ndelay = {10**400}\n", "actuator.delay: must be >= 0 and <= 3 (steps), got <an integer of"),
    (f"[actuator]\ndelay = {{uniform = [0, {10**400}]}}\n", "actuator.delay: must be >= 0 and <= 3"),
    (f"[actuator]\ndelay = {{choice = [1, {-10**400}]}}\n", "actuator.delay: must be >= 0 and <= 3"),
    ("[wall]\nx = " + "7" * 5000 + "\n", "not valid TOML: Exceeds the limit (4300 digits)"),
])
def test_numbers_past_the_float_range_in_a_scenario(tmp_path, text, needle):
    _refused(_toml(tmp_path, text), needle, loaders=("--scenario",))


@pytest.mark.parametrize(("text", "needle"), [
    (f"[wall]\nx = {10**400}\n", "wall.x: must be a finite number (m), got <an integer of about 401 digits>"),
    (f"[task]\nsubsteps = {10**400}\n", "task.substeps: must be >= 1 and <= 1000, got <an integer of about 401"),
    (f"[init]\nx_range = [0.1, {10**400}]\n", "init.x_range: must be a finite number (m)"),
    ("[wall]\nstiffness = 1e400\n", "wall.stiffness: must be finite (N/m), got inf"),
    ("[wall]\nx = " + "7" * 5000 + "\n", "not valid TOML: Exceeds the limit (4300 digits)"),
])
def test_numbers_past_the_float_range_in_a_config(tmp_path, text, needle):
    _refused(_toml(tmp_path, text), needle, loaders=("--config",))


def test_integer_settings_fit_in_64_bits(tmp_path):
    """An integer field open above (``eval_every >= 1``) still takes only what numpy and torch can hold."""
    assert SACSettings(eval_every=MAX_INT).eval_every == MAX_INT
    path = _toml(tmp_path, f"[settings]\neval_every = {MAX_INT + 1}\n")
    _refused(path, "sac.eval_every: must be within ±9223372036854775807 (steps), a 64-bit integer",
             loaders=("--sac-settings", "controller settings"))
    with pytest.raises(ConfigError, match="learning_starts: must be within .* a 64-bit integer"):
        load_sac_settings({"learning_starts": 10**400})


# -- nesting --------------------------------------------------------------------------


def _deep(kind: str, n: int) -> str:
    """A value (or, for ``dotted``, a key) nested ``n`` levels deep."""
    if kind == "array":
        return "[" * n + "]" * n
    if kind == "table":
        return "{a = " * n + "1" + "}" * n
    return ".".join(["a"] * n)


@pytest.mark.parametrize(("text", "needle"), [
    ("[wall]\nx = " + _deep("array", 2000) + "\n", "line 2: arrays and tables nested deeper than 32 levels"),
    ("[wall]\nx = " + _deep("table", 2000) + "\n", "line 2: arrays and tables nested deeper than 32 levels"),
    ("[wall]\n" + _deep("dotted", 1000) + " = 1\n", "wall.a.a.a...: nested deeper than 32 levels"),
    ("[wall]\nx." + _deep("dotted", 1000) + " = 1\n", "wall.x.a.a...: nested deeper than 32 levels"),
    ("[" + _deep("dotted", 1000) + "]\n", "a.a.a.a...: nested deeper than 32 levels"),
    ("[wall]\nx = {choice = [" + _deep("array", 40) + "]}\n", "nested deeper than 32 levels"),
])
def test_deep_nesting_is_refused_before_anything_recurses(tmp_path, text, needle):
    _refused(_toml(tmp_path, text), needle, loaders=tuple(_loaders()))


def test_nesting_up_to_the_cap_parses_and_brackets_in_strings_do_not_count(tmp_path):
    inner = MAX_DEPTH - 1  # the [provenance] table is the first level
    path = _toml(tmp_path, "[provenance]\nnote = " + _deep("array", inner) + "\n")
    note = load_settings(SACSettings, path, "sac")[1]["note"]
    for _ in range(inner - 1):
        (note,) = note
    assert note == []
    with pytest.raises(ConfigError, match=r"provenance.note\[0\]\[0\]\.\.\.: nested deeper than 32 levels"):
        load_settings(SACSettings, _toml(tmp_path, "[provenance]\nnote = " + _deep("array", inner + 1) + "\n"), "sac")
    brackets = "[" * 100 + "{" * 100
    path = _toml(tmp_path, f'description = "{brackets}"  # {brackets}\n'
                           f"[wall]\nmodel = '''{brackets}\n{brackets}'''\n", "strings.toml")
    with pytest.raises(ConfigError, match="wall.model: must be one of 'paper', 'hunt_crossley'"):
        load_scenario(path)  # read and checked: the brackets in its strings and comments are not nesting


# -- choice lists ------------------------------------------------------------------


def test_a_choice_list_is_checked_once_per_distinct_value(tmp_path, monkeypatch):
    calls: list = []
    real = fpctl_scenario.check_field
    monkeypatch.setattr(fpctl_scenario, "check_field", lambda key, value: calls.append(value) or real(key, value))

    def choice(values: list) -> Path:
        return _toml(tmp_path, "[wall]\nx = {choice = [" + ", ".join(map(repr, values)) + "]}\n")

    many = [round(0.6 + i * 1e-4, 6) for i in range(MAX_CHOICES)]  # at the cap, every value distinct
    assert load_scenario(choice(many)).fields["wall.x"].args == tuple(many)
    assert len(calls) == MAX_CHOICES
    calls.clear()
    assert len(load_scenario(choice([0.7, 0.71] * (MAX_CHOICES // 2))).fields["wall.x"].args) == MAX_CHOICES
    assert sorted(set(calls)) == [0.7, 0.71] and len(calls) == 2
    calls.clear()
    with pytest.raises(ConfigError, match=rf"wall.x: choice lists at most {MAX_CHOICES} values, got 5000"):
        load_scenario(choice([0.7] * 5000))
    assert calls == []  # refused by its length alone
    with pytest.raises(ConfigError, match=r"wall.x: must be > 0 and <= 10 \(m\), got 20"):
        load_scenario(choice(many[:-1] + [20.0]))  # the last value is checked like the first


def test_a_5000_value_choice_list_through_config_and_overrides(tmp_path):
    values = ", ".join(str(0.5 + i * 1e-5) for i in range(5000))
    _refused(_toml(tmp_path, "[wall]\nx = {choice = [" + values + "]}\n"), "choice lists at most 1000 values",
             loaders=("--scenario",))
    _refused(_toml(tmp_path, "[wall]\nx = {choice = [" + values + "]}\n"), "wall.x: must be a number (m)",
             loaders=("--config",))


# -- overrides on the command line ------------------------------------------------------


@pytest.mark.parametrize(("item", "needle"), [
    ("wall.x=" + _deep("array", 2048), f"longer than {MAX_OVERRIDE_CHARS} characters"),
    ("wall.x=" + _deep("array", 40), "override wall.x: line 1: arrays and tables nested deeper than 32"),
    ("wall.x=" + _deep("table", 40), "override wall.x: line 1: arrays and tables nested deeper than 32"),
    ("wall.x={" + _deep("dotted", 1000) + " = 1}", "override wall.x: a.a.a.a...: nested deeper than 32"),
    (f"wall.x={10**400}", "wall.x: must be a finite number (m), got <an integer of about 401 digits>"),
    (f"actuator.delay={10**400}", "actuator.delay: must be >= 0 and <= 3"),
    ("wall.x=0.7\n[wall]\nx = 5", "must be one line"),
    ("wall.x=1e400", "wall.x: must be finite"),
])
def test_overrides_are_bounded_like_files(item, needle):
    for apply in (lambda: Config().with_overrides([item]), lambda: plant_overrides([item])):
        with pytest.raises(ConfigError) as exc:
            apply()
        assert needle in _one_line(exc.value)


def test_sac_set_values_are_bounded_too():
    for item, needle in [("batch_size=" + _deep("array", 40), "nested deeper than 32"),
                         (f"eval_every={10**400}", "sac.eval_every: must be within"),
                         ("a\nb=1", "must be one line")]:
        with pytest.raises(ConfigError) as exc:
            key, value = split_override(item)
            load_sac_settings(asdict(SACSettings()) | {key: value})
        assert needle in _one_line(exc.value)


# -- through the command line ----------------------------------------------------------------


def test_the_command_line_gives_one_line_for_each_row(tmp_path, capsys):
    compare = ["compare", "--controllers", "pid", "--episodes", "1", "--out", str(tmp_path / "out")]
    rows = {"deep.toml": "[wall]\nx = " + _deep("array", 2000) + "\n",
            "dotted.toml": "[wall]\n" + _deep("dotted", 1000) + " = 1\n",
            "huge.toml": f"[wall]\nx = {10**400}\n",
            "choice.toml": "[wall]\nx = {choice = [" + ", ".join(["0.7"] * 5000) + "]}\n"}
    for name, text in rows.items():
        path = _toml(tmp_path, text, name)
        one_line_error(capsys, [*compare, "--scenario", str(path)], f"fpctl compare: error: {path}")
        one_line_error(capsys, ["episode", "--config", str(path)], f"fpctl episode: error: {path}")
    if hasattr(os, "mkfifo"):
        os.mkfifo(tmp_path / "fifo")
        one_line_error(capsys, [*compare, "--scenario", str(tmp_path / "fifo")], "not a regular file (a FIFO)")
        one_line_error(capsys, ["episode", "--config", str(tmp_path / "fifo")], "not a regular file (a FIFO)")
        one_line_error(capsys, ["train", "--steps", "10", "--out", str(tmp_path / "run"), "--sac-settings",
                              str(tmp_path / "fifo")], "not a regular file (a FIFO)")
    one_line_error(capsys, ["episode", "--set", "wall.x=" + _deep("table", 50)], "nested deeper than 32 levels")
    one_line_error(capsys, ["episode", "--plant-set", f"wall.x={10**400}"], "wall.x: must be a finite number")
    one_line_error(capsys, ["train", "--steps", "10", "--out", str(tmp_path / "run"), "--sac-set",
                          "batch_size=" + _deep("array", 40)], "nested deeper than 32 levels")


def test_odd_keys_and_paths_stay_on_one_line(tmp_path):
    path = _toml(tmp_path, '[wall]\n"x\\ny\\u2028" = 1\n')
    _refused(path, r"wall.'x\ny\u2028': unknown", loaders=("--scenario", "--config"))
    with pytest.raises(ConfigError) as exc:
        Config.from_toml(tmp_path / "a\nb.toml")
    assert "config file not found: " in _one_line(exc.value)
    with pytest.raises(ConfigError) as exc:
        load_scenario("a" * 5000)  # a name no file system takes
    assert "unknown scenario 'aaa" in _one_line(exc.value)
    with pytest.raises(ConfigError) as exc:
        load_settings(SACSettings, _toml(tmp_path, "provenance = 3\n"), "sac")
    assert "[provenance] must be a table, got 3" in _one_line(exc.value)


# -- the property, fuzzed ---------------------------------------------------------------------

#: Examples per fuzz test in the default run; ``pytest -m slow`` runs :data:`LONG_FUZZ`.
FUZZ = int(os.environ.get("FPCTL_FUZZ_EXAMPLES", "150"))
LONG_FUZZ = 2000
#: An example that has used ten times this many seconds of CPU time is stopped as a hang. CPU time, not the
#: clock's, so that a loaded machine is not taken for a hang; hypothesis's wall-clock deadline is off (on 2 cores
#: shared with three training runs, an example of a 300-deep table took 3.9 s of the clock, past its 3 s).
DEADLINE_S = 3.0

_PLANT = [f"{s}.{f}" for s, fs in PLANT_FIELDS.items() for f in fs]
_CONFIG = [f"{r['section']}.{r['name']}" for r in describe_fields()]
_SAC = [f.name for f in fields(SACSettings)]
_ODD = ["", "é", "\u2028", "\x00", "\x7f", "🙂", "\n", "a\rb", "\\", '"', "'", "ℵ₀", "\u200b", "\ufeff", "\U0010ffff"]


def _quoted(text: str) -> str:
    """``text`` as a TOML basic string (JSON's escapes are TOML's)."""
    return json.dumps(text, ensure_ascii=False)


def _number_list(n: int, kind: str) -> str:
    """A list of ``n`` values, without drawing each one (fast for thousands)."""
    items = {"float": lambda i: repr(0.5 + i * 1e-6), "int": str, "same": lambda i: "0.7",
             "word": lambda i: _quoted("paper" if i % 2 else "hunt_crossley"),
             "mixed": lambda i: ("1", "0.7", '"paper"', "true", "[1]", "{a = 1}", "nan", "inf")[i % 8]}[kind]
    return "[" + ", ".join(items(i) for i in range(n)) + "]"


_SCALARS = st.one_of(
    st.integers().map(str),
    st.integers(-(10**450), 10**450).map(str),
    st.integers(1, 6000).map(lambda n: "9" * n),  # integers with more digits than Python converts
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["1e400", "-1e400", "+nan", "-inf", "0x1F", "0o17", "0b11", "1_000", "1e-400", "5e-324",
                     "1.7976931348623157e308", "true", "false", "1979-05-27", "07:32:00", "1979-05-27T07:32:00Z",
                     "0.7", "0.72", "1", "0", "3", "-1", '"paper"', '"hunt_crossley"', "'auto'"]),
    st.text(max_size=20).map(_quoted),
    st.sampled_from(_ODD).map(_quoted),
    st.text(max_size=8),  # not a TOML value at all
)
_DEEP = st.builds(_deep, st.sampled_from(["array", "table"]), st.integers(0, 3000))
_LONG = st.builds(_number_list, st.integers(0, 6000), st.sampled_from(["float", "int", "same", "word", "mixed"]))
_VALUES = st.recursive(
    st.one_of(_SCALARS, _DEEP, _LONG),
    lambda inner: st.one_of(
        st.lists(inner, max_size=4).map(lambda xs: "[" + ", ".join(xs) + "]"),
        st.builds(lambda kind, xs: f"{{{kind} = [{', '.join(xs)}]}}",
                  st.sampled_from(["uniform", "log_uniform", "choice", "normal"]), st.lists(inner, max_size=4)),
        st.builds(lambda kind, xs: f"{{{kind} = {xs}}}", st.sampled_from(["choice", "uniform"]), _LONG),
        st.dictionaries(st.sampled_from(["a", "uniform", "choice", "x"]), inner, max_size=3).map(
            lambda d: "{" + ", ".join(f"{k} = {v}" for k, v in d.items()) + "}"),
    ),
    max_leaves=6,
)
_NAMES = st.one_of(
    st.sampled_from([k.split(".")[1] for k in _PLANT + _CONFIG] + _SAC),
    st.text(min_size=1, max_size=12).map(_quoted),
    st.sampled_from(_ODD).map(_quoted),
    st.integers(2, 1500).map(lambda n: _deep("dotted", n)),
)
_SECTIONS = st.one_of(st.sampled_from([*PLANT_FIELDS, "task", "reward", "settings", "provenance", "description"]),
                      _NAMES)
_LINES = st.lists(st.tuples(_NAMES, _VALUES).map(lambda kv: f"{kv[0]} = {kv[1]}"), max_size=4)
_HOSTILE = st.builds(
    lambda description, tables, junk: "\n".join(
        ([f"description = {description}"] if description is not None else [])
        + [line for header, lines in tables for line in [f"[{header}]", *lines]]
        + ([junk] if junk else [])) + "\n",
    st.none() | _VALUES,
    st.lists(st.tuples(_SECTIONS, _LINES), max_size=4),
    st.none() | st.text(max_size=30),
)

# Documents of the right form, with values about the allowed ranges (and now and then a hostile one): what gets
# past the parser to the checks of each field, and the scenarios that load.
_NEAR = st.one_of(st.floats(-0.1, 1.1).map(repr), st.floats(0.0, 30000.0).map(repr), st.integers(-1, 5).map(str),
                  st.sampled_from(['"paper"', '"hunt_crossley"', '"auto"', "true", "false", "0.72", "2000", "1e-5"]))
_DISTRIBUTION = st.one_of(
    st.builds(lambda kind, a, b: f"{{{kind} = [{a}, {b}]}}", st.sampled_from(["uniform", "log_uniform"]), _NEAR,
              _NEAR),
    st.lists(_NEAR, min_size=1, max_size=6).map(lambda xs: "{choice = [" + ", ".join(xs) + "]}"),
    st.builds(lambda n: "{choice = " + _number_list(n, "float") + "}", st.integers(MAX_CHOICES - 2, MAX_CHOICES + 2)),
)
_TABLES = {**{s: list(fs) for s, fs in PLANT_FIELDS.items()},
           **{s: [r["name"] for r in describe_fields() if r["section"] == s] for s in ("task", "init", "reward")},
           "settings": _SAC}
_PLAUSIBLE = st.builds(
    lambda description, tables: "\n".join(
        ([f"description = {_quoted(description)}"] if description is not None else [])
        + [line for header, lines in tables for line in [f"[{header}]", *lines]]) + "\n",
    st.none() | st.text(max_size=30),
    st.lists(st.sampled_from(sorted(_TABLES)).flatmap(lambda section: st.tuples(st.just(section), st.lists(
        st.tuples(st.one_of(*[st.sampled_from(_TABLES[section])] * 5, _NAMES),
                  st.one_of(_NEAR, _DISTRIBUTION, _NEAR, _DISTRIBUTION, _VALUES)).map(
            lambda kv: f"{kv[0]} = {kv[1]}"), max_size=5, unique_by=lambda line: line.split(" = ")[0]))),
        max_size=4, unique_by=lambda table: table[0]),
)
#: Bytes that are not UTF-8 (a lone surrogate's, a binary file's) around a plausible document.
_NOT_UTF8 = st.builds(lambda head, text, tail: head + text.encode() + tail,
                      st.binary(max_size=8) | st.just("\ud800".encode("utf-8", "surrogatepass")), _PLAUSIBLE,
                      st.binary(max_size=8))
#: Scenario files in form: plant sections and fields only, values about their ranges (many of them load).
_SCENARIO = st.lists(st.sampled_from(sorted(PLANT_FIELDS)).flatmap(lambda section: st.tuples(
    st.just(section), st.lists(st.tuples(st.sampled_from(PLANT_FIELDS[section]), _NEAR | _DISTRIBUTION),
                               max_size=4, unique_by=lambda kv: kv[0]))), max_size=4, unique_by=lambda t: t[0]).map(
    lambda tables: "".join(f"[{s}]\n" + "".join(f"{k} = {v}\n" for k, v in kv) for s, kv in tables))
_DOCUMENT = st.one_of(_HOSTILE, _PLAUSIBLE, _SCENARIO, _PLAUSIBLE, _SCENARIO, _NOT_UTF8)
_OVERRIDES = st.builds(lambda key, value: f"{key}={value}",
                       st.one_of(*[st.sampled_from(_PLANT + _CONFIG + _SAC)] * 3, st.text(max_size=15)),
                       st.one_of(_NEAR, _NEAR, _DISTRIBUTION, _VALUES, st.text(max_size=40)))


@contextmanager
def _hard_stop(seconds: float):
    """Fail, instead of hanging, when the block has used more than ``seconds`` of this process's CPU time (where
    signals allow it): a parser caught in a loop spends CPU; a machine busy with other work does not count."""
    if not hasattr(signal, "setitimer") or threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum, frame):
        raise TimeoutError(f"still running after {seconds:g} s of CPU time: a hang")

    old = signal.signal(signal.SIGPROF, stop)
    signal.setitimer(signal.ITIMER_PROF, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.signal(signal.SIGPROF, old)


def _returns_or_says_why(load, *args):
    """``load(*args)``'s result, or None when it raised an FpctlError of one line (anything else fails the test)."""
    with _hard_stop(10 * DEADLINE_S):
        try:
            return load(*args)
        except FpctlError as exc:
            _one_line(exc)
            return None


def _check_document(text: str | bytes, path: Path) -> None:
    path.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8", "surrogatepass"))
    scenario = _returns_or_says_why(load_scenario, path)
    if scenario is not None:  # a scenario that loads draws valid plants (both ends of every range are checked)
        assert isinstance(scenario, Scenario)
        plant, drawn = scenario.draw(Config(), seed=0)
        assert isinstance(plant, Config) and set(drawn) == set(scenario.fields)
    config = _returns_or_says_why(Config.from_toml, path)
    assert config is None or isinstance(config, Config)
    found = _returns_or_says_why(load_settings, SACSettings, path, "sac")
    assert found is None or isinstance(found[0], SACSettings)


def _check_override(item: str) -> None:
    config = _returns_or_says_why(lambda: Config().with_overrides([item]))
    assert config is None or isinstance(config, Config)
    plant = _returns_or_says_why(plant_overrides, [item])
    assert plant is None or isinstance(plant.draw(Config(), seed=0)[0], Config)
    split = _returns_or_says_why(split_override, item)
    if split is not None:
        found = _returns_or_says_why(load_sac_settings, asdict(SACSettings()) | {split[0]: split[1]})
        assert found is None or isinstance(found, SACSettings)


_FUZZ_SETTINGS = {"deadline": None, "suppress_health_check": [
    HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.function_scoped_fixture]}


@settings(max_examples=FUZZ, **_FUZZ_SETTINGS)
@given(text=_DOCUMENT)
def test_fuzzed_toml_files_load_or_say_why_in_one_line(text, tmp_path):
    _check_document(text, tmp_path / "fuzzed.toml")


@settings(max_examples=FUZZ, **_FUZZ_SETTINGS)
@given(item=_OVERRIDES)
def test_fuzzed_overrides_apply_or_say_why_in_one_line(item):
    _check_override(item)


@pytest.mark.slow
@settings(max_examples=LONG_FUZZ, **_FUZZ_SETTINGS)
@given(text=_DOCUMENT)
def test_fuzzed_toml_files_long_search(text, tmp_path):
    _check_document(text, tmp_path / "fuzzed.toml")


@pytest.mark.slow
@settings(max_examples=LONG_FUZZ, **_FUZZ_SETTINGS)
@given(item=_OVERRIDES)
def test_fuzzed_overrides_long_search(item):
    _check_override(item)


def test_the_fuzzed_shapes_reach_every_loader_s_limits():
    """The strategies above hold the shapes of the probe (a search that never meets them would prove nothing)."""
    found = {"deep": False, "long": False, "huge": False}

    @settings(max_examples=200, database=None, suppress_health_check=list(HealthCheck))
    @given(text=_DOCUMENT)
    def look(text):
        text = text.decode(errors="replace") if isinstance(text, bytes) else text
        found["deep"] |= "[" * (MAX_DEPTH + 1) in text or "{a = " * (MAX_DEPTH + 1) in text or \
            ".".join(["a"] * (MAX_DEPTH + 1)) in text
        found["long"] |= text.count(",") > MAX_CHOICES
        found["huge"] |= any(len(t) > 309 and t.strip("-").isdigit() for t in text.replace(",", " ").split())

    look()
    assert found == {"deep": True, "long": True, "huge": True}, found

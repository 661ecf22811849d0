"""Bad input, half-written results and unverified files: one clear line and exit status 2, or the right
behaviour (issue 15's table, row by row), and a fuzz test over the command line."""

from __future__ import annotations

import importlib.util
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from _cli import one_line_error
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fpctl import config as fpctl_config
from fpctl.cli import main
from fpctl.config import Config, describe_fields
from fpctl.env import ForcePositionEnv, ResetOptionError, SimulationDiverged

# -- files given as input ------------------------------------------------------------


def test_config_that_is_binary_or_a_folder(tmp_path, capsys):
    binary = tmp_path / "bin.toml"
    binary.write_bytes(bytes(range(128, 256)))
    one_line_error(capsys, ["episode", "--config", str(binary)], "bin.toml", "not a text file")
    one_line_error(capsys, ["episode", "--config", str(tmp_path)], "is a folder")


def test_config_loads_on_python_310_through_tomli(monkeypatch):
    """On Python 3.10 (which pyproject admits) the config module takes tomli, TOML's parser before 3.11."""
    import sys
    import types

    import tomllib

    tomli = types.ModuleType("tomli")
    tomli.load, tomli.loads, tomli.TOMLDecodeError = tomllib.load, tomllib.loads, tomllib.TOMLDecodeError
    monkeypatch.setitem(sys.modules, "tomli", tomli)
    monkeypatch.setattr(sys, "version_info", (3, 10, 13, "final", 0))
    spec = importlib.util.spec_from_file_location("fpctl_config_on_310", fpctl_config.__file__)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, spec.name, module)  # dataclasses look their module up there
    spec.loader.exec_module(module)  # a copy of the module: fpctl.config itself is untouched
    assert module.tomllib is tomli
    toml = Path(fpctl_config.__file__).parents[1] / "rl" / "sac.toml"
    assert module.load_toml(toml) == fpctl_config.load_toml(toml)
    assert module.split_override("task.duration=4") == ("task.duration", 4)


def test_policy_files_are_bounded_before_anything_is_allocated(tmp_path):
    from safetensors.numpy import save_file

    from fpctl.controllers.sac import shipped_policy
    from fpctl.learn.policy import PolicyError, load_policy, policy_paths

    w_path, j_path = policy_paths(shipped_policy(42))
    desc = json.loads(j_path.read_text())

    def policy(name: str, arch: dict | None = None, text: str | None = None, weights: bytes | None = None) -> Path:
        d = dict(desc, architecture=dict(desc["architecture"], **(arch or {})))
        (tmp_path / f"{name}.json").write_text(text if text is not None else json.dumps(d))
        (tmp_path / f"{name}.safetensors").write_bytes(weights if weights is not None else w_path.read_bytes())
        return tmp_path / name

    for name, arch, match in [("neg", {"hidden": [-1, 256, 128]}, r"hidden\[0\] must be a whole number in \[1, 4096\]"),
                              ("huge", {"hidden": [6000, 6000, 6000]}, r"hidden\[0\] must be a whole number"),
                              ("deep", {"hidden": [256, 256, 128, 64]}, "list of 3 layer widths"),
                              ("float", {"obs_dim": 9.5}, "obs_dim must be a whole number"),
                              ("many", {"hidden": [4096, 4096, 4096]}, "parameters; at most")]:
        with pytest.raises(PolicyError, match=match):
            load_policy(policy(name, arch))
    with pytest.raises(PolicyError, match="not valid JSON"):
        load_policy(policy("nested", text='{"a": ' * 100_000 + "1" + "}" * 100_000))
    # int32 weights of the right shapes: refused, not silently an all-zero policy
    from safetensors.numpy import load_file

    ints = {k: v.astype(np.int32) for k, v in load_file(str(w_path)).items()}
    save_file(ints, str(tmp_path / "ints.tmp"))
    with pytest.raises(PolicyError, match="is I32; weights must be floating point"):
        load_policy(policy("ints", weights=(tmp_path / "ints.tmp").read_bytes()))
    # a tensor of another shape than the description's is told by name, from the header
    with pytest.raises(PolicyError, match=r"tensor latent\.0\.(weight|bias) has shape \[256\]"):
        load_policy(policy("wide", {"hidden": [255, 256, 128]}))


def test_run_folder_state_errors_name_the_file(tmp_path, capsys):
    from fpctl.learn.settings import SACSettings
    from fpctl.train import train

    run = tmp_path / "run"
    train(run, seed=1, steps=120, settings=SACSettings(hidden1=16, hidden2=16, hidden3=8, learning_starts=100,
                                                         buffer_size=500, eval_every=10**6, checkpoint_every=100))
    state = run / "checkpoint" / "state.json"
    good = json.loads(state.read_text())
    for change, needle in [({"seed": None}, "'seed' must be a whole number"), ({"step": "abc"}, "'step' must be")]:
        state.write_text(json.dumps(good | change))
        one_line_error(capsys, ["export", str(run), "--out", str(tmp_path / "p")], "state.json", needle)
    state.write_text(json.dumps(good))
    (run / "settings.json").write_text("{}")
    one_line_error(capsys, ["export", str(run), "--out", str(tmp_path / "p")], "settings.json", "no 'config' entry")


# -- options ------------------------------------------------------------------------


def test_options_that_were_tracebacks(tmp_path, capsys):
    one_line_error(capsys, ["rollout", "--controller", "pid,hybrid"], "--controller: one controller per rollout")
    one_line_error(capsys, ["episode", "--set", "init.x_range=[5,6]"], "init.x_range, init.y_range",
                    "cannot be reached")
    one_line_error(capsys, ["tune", "pid", "--train-episodes", "0"], "--train-episodes: must be >= 1")
    one_line_error(capsys, ["model", "--v", "1e200,1e200", "--json"], "not finite")
    run = tmp_path / "nothing"
    for n in ("-1", "0"):
        one_line_error(capsys, ["export", str(run), "--out", str(tmp_path / "p"), "--episodes", n],
                        "--episodes: must be >= 1")


def test_joint_vectors_have_one_number_per_joint_of_the_arm(capsys):
    three = ["--set", "arm.urdf=planar_3dof"]
    for option in ("--q", "--v", "--tau"):
        one_line_error(capsys, ["model", *three, option, "0.1,0.2"], f"{option}: expected 3 finite numbers",
                        "one per joint of the 3-joint arm", "'0.1,0.2'")
        one_line_error(capsys, ["model", *three, option, "0.1,0.2,0.3,0.4"], f"{option}: expected 3 finite")
        one_line_error(capsys, ["model", option, "0.1,0.2,0.3"], f"{option}: expected 2 finite numbers",
                        "one per joint of the 2-joint arm")
    one_line_error(capsys, ["model", *three, "--q", "0.1,x,0.3"], "--q: expected 3 numbers separated by commas")
    one_line_error(capsys, ["model", *three, "--f-ext", "1,2,3"], "--f-ext: expected 2 finite numbers (Fx,Fy)")


def test_outputs_are_checked_before_any_work(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("")
    for argv in (["compare", "--controllers", "pid", "--episodes", "1"], ["rollout", "--controller", "pid"],
                 ["train", "--steps", "10"], ["train", "--seeds", "1,2", "--steps", "10"],
                 ["sweep", "pareto", "--controller", "mpc"], ["robustness", "--controllers", "pid"],
                 ["plot", "training", "rl/logs/seed42"]):
        one_line_error(capsys, [*argv, "--out", str(afile)], "--out", "is not a folder")
        one_line_error(capsys, [*argv, "--out", str(afile / "sub")], "--out", "is a file")
    one_line_error(capsys, ["tune", "pid", "--out", str(tmp_path)], "--out", "is a folder")
    if os.geteuid() != 0:  # root writes anywhere
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o555)
        one_line_error(capsys, ["compare", "--controllers", "pid", "--episodes", "1", "--out", str(ro / "x")],
                        "cannot write into")


def test_compare_replaces_its_folder_as_a_whole(tmp_path, monkeypatch):
    from fpctl import compare

    out = tmp_path / "cmp"
    compare.compare(["pid"], Config(), episodes=1, out=out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert set(before) == {"episodes.csv", "summary.json", "table1.md", "fig8.png"}

    def killed(*args, **kwargs):
        raise KeyboardInterrupt  # the run is stopped while the figure is drawn

    monkeypatch.setattr(compare, "fig8", killed)
    with pytest.raises(KeyboardInterrupt):
        compare.compare(["pid"], Config(), episodes=2, out=out)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # the old result, whole
    assert not list(tmp_path.glob(".cmp.*"))  # and nothing half-written beside it
    monkeypatch.undo()
    compare.compare(["pid"], Config(), episodes=2, out=out)
    assert json.loads((out / "summary.json").read_text())["protocol"]["episodes"] == 2


# -- the environment ---------------------------------------------------------------


def test_diverging_physics_stops_with_a_clear_error(capsys):
    env = ForcePositionEnv(Config().with_overrides(["task.dt=1.0", "task.substeps=1"]))
    env.reset(seed=1000)
    with pytest.raises(SimulationDiverged, match=r"diverged at step \d+ \(q = .*q_dot = .*sub-step is 1000 ms"):
        for _ in range(5):
            env.step(np.ones(2))
    one_line_error(capsys, ["episode", "--set", "task.dt=1.0", "--set", "task.substeps=1"], "diverged at step")


@pytest.mark.parametrize(("options", "match"), [({"v": [1e6, 1e6]}, r"v must be 2 numbers in \[-100, 100\]"),
                                                ({"target_y": 1e300}, r"target_y must be in \[-10, 10\]"),
                                                ({"q": [0.0, 1e9]}, r"q must be 2 numbers in"),
                                                ({"ee": [0.4, float("inf")]}, "finite")])
def test_reset_options_out_of_range_are_refused(options, match):
    with pytest.raises(ResetOptionError, match=match):
        ForcePositionEnv().reset(seed=0, options=options)


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
def test_a_non_finite_action_is_refused_not_clipped(bad):
    env = ForcePositionEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be finite"):
        env.step(np.array([bad, 0.0]))


# -- compiled code caches ------------------------------------------------------------


def test_a_corrupt_compiled_library_is_rebuilt(tmp_path, monkeypatch):
    import casadi as ca

    from fpctl import _codegen

    monkeypatch.setenv("FPCTL_CACHE", str(tmp_path))
    x = ca.SX.sym("x")
    fn = ca.Function("fpctl_probe", [x], [2 * x + 1])
    lib = _codegen.compile_function(fn, "fpctl_probe")
    record = lib.with_name(lib.name + ".sha256")
    assert record.read_text().strip() == _codegen._sha256(lib)
    assert lib.parent.stat().st_mode & 0o777 == 0o700
    # A garbage file where the library was: not returned (its SHA-256 is not the recorded one), rebuilt.
    lib.write_bytes(b"\x7fELF garbage" * 100)
    assert _codegen.compile_function(fn, "fpctl_probe") == lib
    assert record.read_text().strip() == _codegen._sha256(lib)
    # A library whose record matches but which does not load (both written over): rebuilt once, then loaded.
    # (Nothing here overwrites a library this process has loaded: that would change its mapped code.)
    lib.unlink()
    lib.write_bytes(b"not a library")
    record.write_text(_codegen._sha256(lib) + "\n")
    loaded = _codegen.load_compiled(fn, "fpctl_probe", lambda p: ca.external("fpctl_probe", str(p)))
    assert float(loaded(3.0)) == 7.0
    assert record.read_text().strip() == _codegen._sha256(lib)
    # The key holds the compiler and its flags: another compiler builds anew.
    monkeypatch.setattr(_codegen, "_compiler_identity", lambda cc: "another compiler")
    assert _codegen.compile_function(fn, "fpctl_probe") != lib


def test_the_mpc_has_a_time_budget_per_step_in_real_time_mode():
    from fpctl.controllers import make

    env = ForcePositionEnv()
    obs, _ = env.reset(seed=1000)
    ctrl = make("mpc", settings={"realtime": True, "max_iter": 3, "time_budget": 1e-5, "cold_time_budget": 10.0,
                                 "max_delay": 0})
    ctrl.reset()
    for _ in range(5):
        obs, *_ = env.step(ctrl.act(obs) / env.tau_max)
    report = ctrl.report()
    # The first (cold) solve had its budget and ran its 30 iterations; every later one ran out of 10 µs after
    # its first iteration, which it keeps (a step's least work), and stopped there: no fallback. (No delay
    # detection: a detected delay starts its problem cold, under the cold budget.)
    assert report["count_budget_hits"] == 4 and report["count_solver_failures"] == 0
    assert report["count_iterations"] == 30 + 4 and report["most_step_iterations"] == 30


# -- the command line, fuzzed --------------------------------------------------------

_KEYS = [f"{f['section']}.{f['name']}" for f in describe_fields()]
_VALUES = st.one_of(
    st.integers(-10**6, 10**6).map(str), st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["true", "false", "[1, 2]", "[]", "'x'", '"paper"', "nan", "inf", "-inf", "1e308", "-1e308",
                     "[5, 6]", "{a = 1}", "", "=", "[[1]]", '"hunt_crossley"', "0", "-0.0"]),
    st.text(max_size=12),
)
_SETS = st.lists(st.tuples(st.one_of(st.sampled_from(_KEYS), st.text(max_size=15)), _VALUES), max_size=3)


#: Examples per fuzz test: a few dozen in the default run; FPCTL_FUZZ_EXAMPLES=2000 for a long search.
FUZZ = int(os.environ.get("FPCTL_FUZZ_EXAMPLES", "60"))


@settings(max_examples=FUZZ, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(sets=_SETS, command=st.sampled_from(["model", "episode"]), seed=st.integers(-5, 2**40))
def test_fuzzed_command_lines_exit_0_or_2_and_never_trace_back(sets, command, seed, capsys):
    argv = [command] + [a for k, v in sets for a in ("--set", f"{k}={v}")]
    if command == "episode":
        argv += ["--seed", str(seed), "--policy", "zero"]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own usage errors: exit status 2, its usage line
        code = exc.code
    err = capsys.readouterr().err
    assert code in (0, 2), (argv, err)
    assert "Traceback" not in err
    if code == 2 and "usage:" not in err:
        assert err.count("\n") == 1, (argv, err)


_PATHS = st.sampled_from(["", "afile", "afile/sub", "adir", "missing/deeper", "bin.toml", ".", "a\nb"])


@settings(max_examples=max(FUZZ // 3, 10), deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(config=_PATHS, out=_PATHS, episodes=st.integers(-3, 1), seed=st.integers(-3, 2**31))
def test_fuzzed_paths_and_counts_exit_0_or_2(config, out, episodes, seed, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("afile").write_text("x")
    Path("adir").mkdir(exist_ok=True)
    Path("bin.toml").write_bytes(b"\xff\xfe\x00garbage")
    argv = ["compare", "--controllers", "pid", "--episodes", str(episodes), "--seed", str(seed), "--quiet"]
    argv += ["--config", config] if config else []
    argv += ["--out", out] if out else ["--out", "results"]
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code in (0, 2), (argv, err)
    assert "Traceback" not in err


@pytest.mark.parametrize(("name", "option", "value", "message"), [
    ("impedance", "--search", "k_z=1:2", "--search: k_z is not a number"),
    ("impedance", "--search", "k_x=1", "must be FIELD=LOW:HIGH"),
    ("impedance", "--search", "k_x=-1:2", "leaves the allowed range of k_x"),
    ("impedance", "--search", "k_x=5:2", "low < high"),
    ("impedance", "--search", "k_x=1:nan", "low < high"),
    ("pid", "--search", "kp_x=1:2", "fixed grid"),
    ("hybrid", "--require", "contact_ratio=0.9", "must be METRIC>=VALUE"),
    ("hybrid", "--require", "ret>=3000", "METRIC one of pos_error"),
    ("hybrid", "--require", "contact_ratio>=x", "'x' is not a number"),
    ("hybrid", "--require", "force_error<=inf", "must be finite"),
    ("pid", "--require", "contact_ratio>=0.9", "fixed grid"),
])
def test_tune_search_bounds_and_requirements_are_checked(capsys, name, option, value, message):
    one_line_error(capsys, ["tune", name, option, value], message)


def test_what_argparse_refuses_is_one_line_too(capsys):
    """A choice, a type or a missing argument argparse itself refuses: exit status 2, one line naming the option
    (argparse alone would print its usage first)."""
    one_line_error(capsys, ["compare", "--executor", "foo"], "argument --executor: invalid choice: 'foo'")
    one_line_error(capsys, ["compare", "--episodes", "x"], "argument --episodes: invalid int value: 'x'")
    one_line_error(capsys, ["nosuch"], "argument COMMAND: invalid choice")
    one_line_error(capsys, [], "the following arguments are required: COMMAND")
    assert main(["--version"]) == 0 and capsys.readouterr().out.startswith("fpctl ")

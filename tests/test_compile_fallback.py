"""A compiled gradient step that cannot be built does not end the training (issue 26 row 11).

The failures are made by a stand-in for ``torch.compile`` that raises where
Inductor does (at a loss's first call, or at its first ``backward()``), and once
for real, with no C++ compiler, in a fresh process.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch as th
from torch._dynamo.exc import BackendCompilerFailed
from torch._inductor.exc import CppCompileError

from fpctl.env import ForcePositionEnv
from fpctl.learn import fast
from fpctl.learn.sac import PaperSAC
from fpctl.learn.settings import SACSettings

TINY = {"hidden1": 16, "hidden2": 16, "hidden3": 8, "learning_starts": 100, "buffer_size": 2000, "batch_size": 32,
        "bf16": False}
LINE = "fpctl: the compiled gradient step could not be built ({}); training goes on with the eager step\n"
STEPS = 6  # gradient steps of a run


def _failure() -> BackendCompilerFailed:
    """What Dynamo raises when Inductor's C++ compile fails (a removed cache: the source file is gone)."""
    inner = CppCompileError(["g++", "/cache/ab/cab.cpp", "-o", "/cache/ab/cab.so"], "cc1plus: fatal error: "
                            "/cache/ab/cab.cpp: No such file or directory")
    return BackendCompilerFailed(th.compile, inner, None)


REASON = "CppCompileError: C++ compile error"


class _FailingBackward(th.autograd.Function):
    """The identity, whose backward raises as a backward graph that cannot be compiled does."""

    @staticmethod
    def forward(ctx, x):  # type: ignore[no-untyped-def]
        return x.clone()

    @staticmethod
    def backward(ctx, grad):  # type: ignore[no-untyped-def]
        raise _failure()


def _broken_compile(loss: str, where: str, built: list[str]):
    """A ``torch.compile`` under which the loss named ``loss`` fails at ``where``: ``"compile"`` (torch.compile
    itself), ``"forward"`` (its first call) or ``"backward"``; the other loss runs as written."""

    def compile(fn, **kwargs):  # type: ignore[no-untyped-def]
        built.append(fn.__name__)
        if fn.__name__ != loss:
            return fn
        if where == "compile":
            raise _failure()

        def call(*args):  # type: ignore[no-untyped-def]
            if where == "forward":
                raise _failure()
            total, *rest = fn(*args)
            return (_FailingBackward.apply(total), *rest)

        return call

    return compile


def _trained(compile: bool, steps: int = STEPS) -> PaperSAC:
    model = PaperSAC(ForcePositionEnv(curriculum=True), SACSettings(**TINY, compile=compile), seed=3)
    model.learn(TINY["learning_starts"] + steps)
    return model


def _state(model: PaperSAC) -> dict[str, th.Tensor]:
    """Every number training changes: weights, the temperature, the optimisers' moments and step counts."""
    out = {f"policy.{k}": v for k, v in model.policy.state_dict().items()} | {"log_alpha": model.log_ent_coef}
    for name in ("actor", "critic"):
        opt = getattr(model, name).optimizer
        out |= {f"{name}.opt.{i}.{k}": v for i, st in enumerate(opt.state.values()) for k, v in st.items()}
    out |= {f"alpha.opt.{k}": v for st in model.ent_coef_optimizer.state.values() for k, v in st.items()}
    return out


def _assert_same(a: PaperSAC, b: PaperSAC) -> None:
    sa, sb = _state(a), _state(b)
    assert sa.keys() == sb.keys() and len(sa) > 40
    for k in sa:
        assert th.equal(sa[k], sb[k]), k


@pytest.fixture(scope="module")
def eager() -> PaperSAC:
    return _trained(compile=False)


@pytest.mark.parametrize(("loss", "where"), [
    ("critic_loss", "compile"), ("critic_loss", "forward"), ("critic_loss", "backward"),
    ("actor_loss", "forward"),  # after the critics' Adam step has changed them
    ("actor_loss", "backward"),
])
def test_a_step_that_cannot_compile_trains_on_with_the_eager_step(loss, where, eager, monkeypatch, capfd):
    """Training completes with every gradient step, as an eager run of the same seed to the bit (nothing of
    the failed step applied, the same minibatches and noise), says so in one line and compiles once."""
    built = []
    monkeypatch.setattr(th, "compile", _broken_compile(loss, where, built))
    capfd.readouterr()
    model = _trained(compile=True)
    assert capfd.readouterr().err == LINE.format(REASON)
    assert model._n_updates == eager._n_updates == STEPS
    assert not model._fast.compiled and model._fast.failure == model._compile_failure == REASON
    tried = ["critic_loss"] if where == "compile" else ["critic_loss", "actor_loss"]
    assert built == tried
    _assert_same(model, eager)
    model.learn(3, reset_num_timesteps=False)  # a later learn() long enough to compile does not try again
    assert model._n_updates == STEPS + 3 and capfd.readouterr().err == "" and built == tried


def test_a_compiled_step_that_works_is_kept(monkeypatch):
    """The first compiled step's copy of the state is for a failure only: a step that compiles (here one
    that runs the losses as written) is the compiled one from then on."""
    monkeypatch.setattr(th, "compile", lambda fn, **kwargs: fn)
    model = _trained(compile=True, steps=2)
    assert model._fast is not None and model._fast.compiled and model._fast.failure is None
    assert model._compile_failure is None and model._n_updates == 2


def test_inductors_processes_do_not_import_from_the_current_folder(tmp_path, monkeypatch):
    """Inductor's workers and CPU probes get this process's sys.path as PYTHONPATH: without the current folder."""
    from torch._inductor.utils import python_subprocess_env

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", ["", str(tmp_path), "relative/dir", *sys.path])
    monkeypatch.setenv("TORCH_CUSTOM_PYTHONPATH", "")
    monkeypatch.delenv("TORCH_CUSTOM_PYTHONPATH")
    fast._workers_off_the_current_folder()
    path = python_subprocess_env()["PYTHONPATH"].split(os.pathsep)
    assert "" not in path and str(tmp_path) not in path and "relative/dir" not in path
    assert os.path.dirname(os.path.dirname(th.__file__)) in path  # where torch is, for the workers
    monkeypatch.setenv("TORCH_CUSTOM_PYTHONPATH", "/the/users/choice")
    fast._workers_off_the_current_folder()
    assert python_subprocess_env()["PYTHONPATH"] == "/the/users/choice"


def test_no_cpp_compiler_in_a_fresh_process(tmp_path):
    """For real: ``CXX`` names no compiler and the cache is empty; the run trains to its end, eagerly, as an
    uncompiled run of the same seed does, and says why in one line."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("TORCHINDUCTOR_", "TORCH_CUSTOM"))}
    env |= {"CXX": str(tmp_path / "no-such-c++"), "FPCTL_CACHE": str(tmp_path / "cache")}
    script = (
        "import sys, torch\n"
        "from fpctl.env import ForcePositionEnv\n"
        "from fpctl.learn.sac import PaperSAC\n"
        "from fpctl.learn.settings import SACSettings\n"
        f"tiny = {TINY!r}\n"
        "def run(compile):\n"
        "    m = PaperSAC(ForcePositionEnv(curriculum=True), SACSettings(**tiny, compile=compile), seed=3)\n"
        f"    m.learn(tiny['learning_starts'] + {STEPS})\n"
        "    return m\n"
        "eager, model = run(False), run(True)\n"
        "a, b = eager.policy.state_dict(), model.policy.state_dict()\n"
        "print(model._n_updates, not model._fast.compiled, all(torch.equal(a[k], b[k]) for k in a))\n"
    )
    done = subprocess.run([sys.executable, "-c", script], env=env, cwd=tmp_path, capture_output=True, text=True,
                          timeout=600, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == [str(STEPS), "True", "True"]
    lines = [line for line in done.stderr.splitlines() if line.startswith("fpctl:")]
    assert len(lines) == 1 and "could not be built (InvalidCxxCompiler: No working C++ compiler" in lines[0]
    assert lines[0].endswith("training goes on with the eager step")

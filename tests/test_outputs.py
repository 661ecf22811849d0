"""Nothing lost, nothing stale, nothing run from the current folder: one writer per output, folders swapped
whole and recovered after a kill at either rename, signals that stop a command and its workers in one line,
full disks in one line, and worker processes that never import from the folder they were started in."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fpctl._io import FolderInUse, deferred_signals, output_lock, recover_folder, whole_folder
from fpctl.cli import main

FPCTL = [sys.executable, "-c", "from fpctl.cli import main; raise SystemExit(main())"]
ROOT = Path(__file__).resolve().parents[1]
RESULT_FILES = ["episodes.csv", "fig8.png", "summary.json", "table1.md"]
TINY = ["--sac-set", "hidden1=16", "--sac-set", "hidden2=16", "--sac-set", "hidden3=8", "--sac-set",
        "learning_starts=100", "--sac-set", "eval_every=200", "--sac-set", "eval_episodes=1", "--sac-set",
        "checkpoint_every=200", "--sac-set", "bf16=false", "--sac-set", "compile=false"]


def _env() -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(ROOT))


def _one_line(text: str) -> str:
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, text
    return lines[0]


# --- one writer per output ------------------------------------------------------------------------------------

def test_an_output_has_one_writer_and_its_lock_goes_with_it(tmp_path):
    out = tmp_path / "x"
    code = ("import time; from fpctl._io import output_lock\n"
            f"with output_lock({str(out)!r}):\n print('held', flush=True); time.sleep(60)")
    with subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=_env()) as holder:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(FolderInUse, match=rf"--out: {out} is being written by another fpctl process "
                                              rf"\(pid {holder.pid}\)"):
            with output_lock(out):
                pass
        holder.kill()
    with output_lock(out), output_lock(out):  # free again once its holder is dead; re-entrant in a process
        assert (tmp_path / ".x.lock").read_text().strip() == str(os.getpid())
    assert not (tmp_path / ".x.lock").exists()  # released: no lock file left in the user's folder


def _concurrent_compares(out: Path, rounds: int) -> None:
    for r in range(rounds):
        procs = [subprocess.Popen([*FPCTL, "compare", "--controllers", "pid", "--episodes", "2", "--workers",
                                   "1", "--quiet", "--seed", str(seed), "--out", str(out)], env=_env(),
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                 for seed in (1000, 2000)]
        codes, errs = zip(*[(p.wait(), p.stderr.read()) for p in procs])
        for p in procs:
            p.stderr.close()
        assert set(codes) <= {0, 2} and 0 in codes, (r, codes, errs)
        for code, err in zip(codes, errs):
            if code == 2:
                assert "is being written by another fpctl process" in _one_line(err)
        assert sorted(p.name for p in out.iterdir()) == RESULT_FILES, r
        first = json.loads((out / "summary.json").read_text())["protocol"]["first_seed"]
        rows = (out / "episodes.csv").read_text().splitlines()[1:]
        assert first in (1000, 2000) and [r.split(",")[1] for r in rows] == [str(first), str(first + 1)], r
        assert [p.name for p in out.parent.iterdir() if p.name != out.name] == [], r  # no staging left


def test_two_compares_into_one_folder_give_one_complete_result_or_a_refusal(tmp_path):
    _concurrent_compares(tmp_path / "x", rounds=3)


@pytest.mark.slow
def test_two_compares_into_one_folder_fifty_rounds(tmp_path):
    _concurrent_compares(tmp_path / "x", rounds=50)


# --- folders swapped whole, recovered after a kill at either rename --------------------------------------------

_KILL_AT = """
import os, sys
import fpctl._io as io
real, calls = io.replace, []
def replace(src, dst):
    calls.append(1)
    if {when!r} == "before" and len(calls) == {n}:
        os._exit(9)
    real(src, dst)
    if {when!r} == "after" and len(calls) == {n}:
        os._exit(9)
io.replace = replace
from fpctl.cli import main
raise SystemExit(main())
"""


def _killed_at(when: str, n: int, args: list[str]) -> int:
    code = _KILL_AT.format(when=when, n=n)
    return subprocess.run([sys.executable, "-c", code, *args], env=_env(), stdout=subprocess.DEVNULL,
                          stderr=subprocess.PIPE, text=True).returncode


@pytest.mark.parametrize("when, n", [("before", 1), ("after", 1), ("after", 2)])
def test_a_result_folder_survives_a_kill_at_either_rename(tmp_path, when, n):
    """Killed just before the old folder is put aside, between the two renames, or just after the new one is
    in: the folder is the old result or the new one, and the next run leaves no staging behind."""
    out = tmp_path / "x"
    args = ["compare", "--controllers", "pid", "--episodes", "1", "--quiet", "--out", str(out)]
    assert main([*args, "--seed", "1000"]) == 0
    old = (out / "summary.json").read_text()
    assert _killed_at(when, n, [*args, "--seed", "2000"]) == 9
    if (when, n) == ("after", 1):  # the old folder is aside and nothing has the name: moved back first
        assert not out.exists()
        with output_lock(out):
            recover_folder(out)
        assert (out / "summary.json").read_text() == old
    else:
        assert sorted(p.name for p in out.iterdir()) == RESULT_FILES
        assert json.loads((out / "summary.json").read_text())["protocol"]["first_seed"] == (2000 if n == 2 else 1000)
    assert main([*args, "--seed", "3000"]) == 0
    assert json.loads((out / "summary.json").read_text())["protocol"]["first_seed"] == 3000
    assert [p.name for p in tmp_path.iterdir()] == ["x"]


def test_an_interrupted_whole_folder_write_keeps_the_old_folder(tmp_path):
    out = tmp_path / "x"
    with whole_folder(out) as tmp:
        (tmp / "a").write_text("old")
    with pytest.raises(RuntimeError), whole_folder(out) as tmp:
        (tmp / "a").write_text("new")
        raise RuntimeError
    assert (out / "a").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["x"]


def test_signals_wait_for_the_end_of_a_swap():
    got = []
    with pytest.raises(KeyboardInterrupt):
        with deferred_signals():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
            got.append("still here")  # the swap's second rename happens
    assert got == ["still here"]


def _train(out: Path, *extra: str, steps: int = 400) -> list[str]:
    return ["train", "--seed", "3", "--steps", str(steps), "--out", str(out), "--quiet", *TINY, *extra]


@pytest.mark.parametrize("when, n", [("after", 2), ("after", 3)])
def test_a_checkpoint_survives_a_kill_at_either_rename(tmp_path, when, n):
    """Renames 1 (the first checkpoint in), then 2 and 3 (the second: the old one aside, the new one in).
    Killed after 2, ``checkpoint/`` is missing and both copies lie beside it: --resume takes the new one."""
    out = tmp_path / "run"
    assert _killed_at(when, n, _train(out)) == 9
    if n == 2:
        assert not (out / "checkpoint").exists()
        assert (out / ".checkpoint.tmp" / "state.json").is_file()
    assert main(_train(out, "--resume")) == 0
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    assert state["step"] == 400
    assert sorted(p.name for p in out.iterdir()) == [".lock", "checkpoint", "episodes.csv", "evals.csv",
                                                     "policy.json", "policy.safetensors", "settings.json"]


def test_recovery_takes_a_complete_copy_only(tmp_path):
    """A new copy that was still being written (no state.json yet) is never taken for the checkpoint; the old
    one is (also under the name of earlier versions, .checkpoint.old)."""
    from fpctl.train import recover_run

    out = tmp_path / "run"
    for old_name in (".checkpoint.7.old.tmp", ".checkpoint.old"):
        (out / ".checkpoint.tmp").mkdir(parents=True)
        (out / ".checkpoint.tmp" / "weights.safetensors").write_text("half")
        (out / old_name).mkdir()
        (out / old_name / "state.json").write_text("{}")
        recover_run(out)  # as a sweep does before it reads its points' checkpoints
        assert sorted(p.name for p in out.iterdir() if p.name != ".lock") == ["checkpoint"]
        assert (out / "checkpoint" / "state.json").read_text() == "{}"
        (out / "checkpoint" / "state.json").unlink()
        (out / "checkpoint").rmdir()


# --- a run folder is never overwritten by accident ----------------------------------------------------------------

def test_a_finished_run_is_not_overwritten_without_overwrite(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(_train(out)) == 0
    before = {f: (out / f).read_bytes() for f in ("evals.csv", "policy.safetensors", "checkpoint/state.json")}
    capsys.readouterr()
    assert main(_train(out, steps=200)) == 2
    line = _one_line(capsys.readouterr().err)
    assert f"{out} already holds a training run (a checkpoint at step 400)" in line
    assert "--resume" in line and "another --out" in line and "--overwrite" in line
    assert {f: (out / f).read_bytes() for f in before} == before
    assert main(_train(out, "--resume", "--overwrite")) == 2
    assert "give one of them" in _one_line(capsys.readouterr().err)
    assert main(_train(out, "--overwrite", steps=200)) == 0
    assert json.loads((out / "checkpoint" / "state.json").read_text())["step"] == 200
    assert json.loads((out / "policy.json").read_text())["steps"] == 200
    assert [r.split(",")[0] for r in (out / "evals.csv").read_text().splitlines()] == ["step", "200"]


def test_a_run_with_logs_but_no_checkpoint_says_resume_cannot_help(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / "episodes.csv").write_text("step\n")
    assert main(_train(out)) == 2
    line = _one_line(capsys.readouterr().err)
    assert "no checkpoint to resume" in line and "--overwrite" in line


# --- signals ---------------------------------------------------------------------------------------------------

def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"  # a zombie is dead, waiting for its parent to reap it


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "--ppid", str(pid), "-o", "pid="], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads /proc")
@pytest.mark.parametrize("sig, code, word", [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130,
                                                                                     "interrupted")])
def test_a_signal_stops_compare_and_its_workers_in_one_line(tmp_path, sig, code, word):
    out = tmp_path / "x"
    proc = subprocess.Popen([*FPCTL, "compare", "--controllers", "impedance", "--episodes", "2000", "--workers",
                             "2", "--quiet", "--out", str(out)], env=_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while len(kids := _children(proc.pid)) < 3:  # the resource tracker and two workers
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.1)
    time.sleep(1.0)
    proc.send_signal(sig)
    assert proc.wait(timeout=30) == code
    line = _one_line(proc.stderr.read())
    proc.stderr.close()
    assert line.startswith(f"fpctl compare: {word}")
    time.sleep(1.0)
    assert [k for k in kids if _alive(k)] == []
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_ctrl_c_in_train_keeps_the_checkpoint_in_one_line(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([*FPCTL, *_train(out, steps=100_000)], env=_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (out / "checkpoint" / "state.json").is_file():
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=30) == 130
    assert "--resume" in _one_line(proc.stderr.read())
    proc.stderr.close()
    from fpctl.learn.checkpoint import read_state

    assert read_state(out / "checkpoint")["step"] % 200 == 0


# --- the operating system's errors -------------------------------------------------------------------------------

def test_a_full_disk_is_one_line_and_keeps_the_old_result(tmp_path, monkeypatch, capsys):
    out = tmp_path / "x"
    args = ["compare", "--controllers", "pid", "--episodes", "1", "--quiet", "--out", str(out)]
    assert main(args) == 0
    old = {p.name: p.read_bytes() for p in out.iterdir()}

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr("fpctl._io.os.fsync", full)
    capsys.readouterr()
    assert main([*args, "--seed", "7"]) == 1
    line = _one_line(capsys.readouterr().err)
    assert line.startswith(f"fpctl compare: error: {out}/") and "No space left on device (ENOSPC)" in line
    assert {p.name: p.read_bytes() for p in out.iterdir()} == old
    assert [p.name for p in tmp_path.iterdir()] == ["x"]


def test_a_full_disk_in_training_keeps_the_last_checkpoint(tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    assert main(_train(out, steps=200)) == 0
    before = (out / "checkpoint" / "weights.safetensors").read_bytes()

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr("fpctl._io.os.fsync", full)
    capsys.readouterr()
    assert main(_train(out, "--resume", steps=400)) == 1
    line = _one_line(capsys.readouterr().err)
    assert f"{out}/" in line and ".tmp" not in line and "(ENOSPC)" in line
    assert (out / "checkpoint" / "weights.safetensors").read_bytes() == before
    assert not (out / ".checkpoint.tmp").exists()


# --- nothing runs from the current folder ------------------------------------------------------------------------

PLANTED = ("multiprocessing", "contextlib", "ctypes", "json", "subprocess", "signal", "threading", "selectors",
           "runpy", "numpy", "torch", "fpctl")


@pytest.fixture
def planted(tmp_path):
    """A folder of modules named as the standard library's and fpctl's that leave a marker when imported."""
    folder = tmp_path / "hostile"
    folder.mkdir()
    for name in PLANTED:
        (folder / f"{name}.py").write_text(
            f"import os\nopen(os.path.join({str(folder)!r}, 'MARK-{name}-' + str(os.getpid())), 'w').close()\n")
    # The planted files work: a plain `python -c` started there imports one.
    subprocess.run([sys.executable, "-c", "import ctypes"], cwd=folder, check=True,
                   env={k: v for k, v in os.environ.items() if k != "PYTHONSAFEPATH"})
    assert [p.name.split("-")[1] for p in folder.glob("MARK-*")] == ["ctypes"]
    for p in folder.glob("MARK-*"):
        p.unlink()
    return folder


def _fpctl_script() -> str:
    return str(Path(sys.executable).with_name("fpctl"))


@pytest.mark.parametrize("command", [["compare", "--controllers", "pid", "--episodes", "2", "--workers", "2"],
                                     ["robustness", "--controllers", "pid", "--families", "payload", "--values",
                                      "payload=0.5", "--scenarios", "none", "--episodes", "1", "--workers", "2"]])
def test_a_folder_of_planted_modules_runs_nothing(planted, tmp_path, command):
    if not Path(_fpctl_script()).is_file():
        pytest.skip("the fpctl command is not installed beside this Python")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONSAFEPATH", "PYTHONPATH")}
    run = subprocess.run([_fpctl_script(), *command, "--quiet", "--out", str(tmp_path / "out")], cwd=planted,
                         env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert sorted(p.name for p in planted.glob("MARK-*")) == []


def test_torch_compile_probe_started_by_fpctl_runs_nothing_from_the_folder(planted, monkeypatch):
    """Inductor checks the CPU's vector instructions in a `python -c` child that imports ctypes: under an
    fpctl command it does so with PYTHONSAFEPATH set, so a planted ctypes.py is not it."""
    pytest.importorskip("torch._inductor.cpu_vec_isa")
    from torch._inductor import cpu_vec_isa

    import fpctl.cli.inspect as inspect_cmds

    probes = []

    def probe(args):
        probes.append(cpu_vec_isa.VecAVX2()._probe_load(str(planted / "none.so")))
        return 0

    monkeypatch.delenv("PYTHONSAFEPATH", raising=False)
    monkeypatch.setattr(inspect_cmds, "_cmd_controllers", probe)
    monkeypatch.chdir(planted)
    assert main(["controllers"]) == 0
    assert probes == [False]  # the child ran (and failed to load a library that is not there) ...
    assert sorted(p.name for p in planted.glob("MARK-*")) == []  # ... importing nothing from the folder
    assert "PYTHONSAFEPATH" not in os.environ  # the command's setting ends with it

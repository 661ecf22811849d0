"""Every result file names the code that made it: fpctl's version and the git commit of its checkout (or
"not a checkout"), found cheaply and never failing."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest
import tomllib

import fpctl
from fpctl import resources, robustness, sweep
from fpctl.cli import main
from fpctl.config import Config
from fpctl.resources import NOT_A_CHECKOUT, commit_of, source_commit

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--set", "task.duration=0.2"]
needs_git = pytest.mark.skipif(shutil.which("git") is None, reason="needs git")


def _git(cwd: Path, *args: str) -> str:
    return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=cwd, check=True,
                          capture_output=True, text=True).stdout.strip()


@pytest.fixture
def repo(tmp_path) -> Path:
    """A repository of one commit."""
    root = tmp_path / "repo"
    root.mkdir()
    _git(root, "init", "-q", "-b", "main")
    (root / "a.txt").write_text("a\n")
    _git(root, "add", "a.txt")
    _git(root, "commit", "-q", "-m", "one")
    return root


@needs_git
def test_the_commit_is_this_checkouts():
    source_commit.cache_clear()
    got = source_commit()
    head = _git(ROOT, "rev-parse", "HEAD")
    dirty = bool(_git(ROOT, "status", "--porcelain", "--untracked-files=no"))
    assert got == head + ("+dirty" if dirty else "")


@needs_git
def test_the_commit_of_a_repository_and_its_changes(repo):
    head = _git(repo, "rev-parse", "HEAD")
    assert commit_of(repo) == head
    (repo / "new.txt").write_text("untracked\n")
    assert commit_of(repo) == head  # a file git does not track changes nothing
    (repo / "a.txt").write_text("b\n")
    assert commit_of(repo) == head + "+dirty"


@needs_git
def test_a_folder_inside_a_repository_is_not_a_checkout(repo):
    site = repo / "venv" / "site-packages"  # an installed package under someone's repository
    site.mkdir(parents=True)
    assert commit_of(site) == NOT_A_CHECKOUT
    assert commit_of(repo.parent / "nowhere") == NOT_A_CHECKOUT


@needs_git
@pytest.mark.parametrize("packed", [False, True])
def test_without_git_the_files_name_the_commit(repo, monkeypatch, packed):
    head = _git(repo, "rev-parse", "HEAD")
    if packed:
        _git(repo, "pack-refs", "--all")
        assert not (repo / ".git" / "refs" / "heads" / "main").exists()
    monkeypatch.setenv("PATH", "")  # no git to run
    assert commit_of(repo) == head


@needs_git
def test_a_worktree_without_git_names_its_own_commit(repo, monkeypatch, tmp_path):
    _git(repo, "worktree", "add", "-q", "-b", "side", str(tmp_path / "wt"))
    (tmp_path / "wt" / "b.txt").write_text("b\n")
    _git(tmp_path / "wt", "add", "b.txt")
    _git(tmp_path / "wt", "commit", "-q", "-m", "two")
    side = _git(tmp_path / "wt", "rev-parse", "HEAD")
    assert side != _git(repo, "rev-parse", "HEAD")
    monkeypatch.setenv("PATH", "")
    assert commit_of(tmp_path / "wt") == side


@needs_git
def test_a_git_that_hangs_or_fails_does_not_fail(repo, monkeypatch):
    head = _git(repo, "rev-parse", "HEAD")

    def hangs(*args, **kwargs):
        raise subprocess.TimeoutExpired(args[0], kwargs.get("timeout"))

    monkeypatch.setattr(resources.subprocess, "run", hangs)
    assert commit_of(repo) == head
    (repo / ".git" / "HEAD").write_text("garbage")
    assert commit_of(repo) == NOT_A_CHECKOUT


# -- the result files ---------------------------------------------------------------------------------------------


def _stamped(record: dict) -> None:
    assert record["fpctl_version"] == fpctl.__version__
    assert record["fpctl_commit"] == source_commit()


def test_compare_robustness_and_sweep_results_name_the_commit(tmp_path):
    assert main(["compare", "--controllers", "pid", "--episodes", "1", "--quiet", "--out", str(tmp_path / "c"),
                 *SHORT]) == 0
    _stamped(json.loads((tmp_path / "c" / "summary.json").read_text()))
    assert main(["robustness", "--controllers", "pid", "--families", "delay", "--values", "delay=0,1", "--scenarios",
                 "none", "--episodes", "1", "--workers", "1", "--quiet", "--out", str(tmp_path / "r"), *SHORT]) == 0
    _stamped(json.loads((tmp_path / "r" / "robustness.json").read_text()))
    _stamped(json.loads((tmp_path / "r" / "points" / "pid" / "nominal.json").read_text()))
    cfg = Config().with_overrides(["task.duration=0.2"])
    plan = robustness.make_plan(["pid"], cfg, {"delay": (0,)}, [], tmp_path / "r", episodes=1)
    assert "fpctl_commit" not in plan.points[0].key()  # the code's commit is recorded, not part of the key
    sweep.run_jobs(sweep.make_jobs("mpc", (0.5,), tmp_path / "s", config=cfg, episodes=1), workers=1)
    sweep.write_report(tmp_path / "s")
    _stamped(json.loads((tmp_path / "s" / "pareto.json").read_text()))
    _stamped(json.loads(next((tmp_path / "s").glob("mpc/*/result.json")).read_text()))


def test_tune_and_train_record_the_commit(tmp_path):
    out = tmp_path / "hybrid.toml"
    assert main(["tune", "hybrid", "--set", "task.duration=1.0", "--train-episodes", "1", "--maxiter", "1", "--out",
                 str(out)]) == 0
    _stamped(tomllib.loads(out.read_text())["provenance"])
    tiny = [f"--sac-set={s}" for s in ("hidden1=16", "hidden2=16", "hidden3=8", "learning_starts=50",
                                       "eval_every=100", "eval_episodes=1", "checkpoint_every=100", "bf16=false",
                                       "compile=false")]
    run = tmp_path / "run"
    assert main(["train", "--steps", "100", "--quiet", "--out", str(run), *SHORT, *tiny]) == 0
    _stamped(json.loads((run / "settings.json").read_text()))
    _stamped(json.loads((run / "policy.json").read_text()))  # the exported policy, too

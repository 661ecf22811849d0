"""A training run reports its own health: a greedy policy that presses the wall at the wrong height for
evaluations in a row is told once, in one line, and marked in ``fpctl plot training``'s Fig. 5."""

from __future__ import annotations

import csv
import io

import pytest

from fpctl.config import Config
from fpctl.learn.settings import SACSettings
from fpctl.metrics import OFFSET_EVALS, OFFSET_HEIGHT, height_offsets


def _rows(errors, contact=0.96, start=5000, every=5000):
    return [{"step": start + i * every, "ss_y_error": e, "contact_ratio": contact} for i, e in enumerate(errors)]


def test_a_height_offset_is_evaluations_in_a_row_in_contact_above_the_threshold():
    stuck, fine = 0.15, 0.01
    assert height_offsets(_rows([stuck] * OFFSET_EVALS)) == [(0, OFFSET_EVALS - 1)]
    assert height_offsets(_rows([stuck] * (OFFSET_EVALS - 1) + [fine] + [stuck] * (OFFSET_EVALS - 1))) == []
    assert height_offsets(_rows([fine, *[stuck] * 6, fine, *[stuck] * 5])) == [(1, 6), (8, 12)]
    assert height_offsets(_rows([OFFSET_HEIGHT] * 9)) == []  # at the threshold: not above it
    assert height_offsets(_rows([stuck] * 9, contact=0.2)) == []  # not pressing the wall: still learning
    assert height_offsets([{"step": 1, "contact_ratio": 0.96, "pos_error": 0.2}] * 9) == []  # an old log
    as_read = list(csv.DictReader(io.StringIO("step,contact_ratio,ss_y_error\n" + "5,0.9,0.2\n" * 5)))
    assert height_offsets(as_read) == [(0, 4)]  # evals.csv's strings


def test_training_warns_once_in_one_line(tmp_path, capsys):
    from fpctl.train import _Run

    run = _Run(tmp_path, Config(), SACSettings(), seed=43)
    rows = _rows([0.9, 0.5, *[0.16] * 3, 0.128, 0.2, 0.01, *[0.2] * 9])
    for row in rows[:2]:
        row["contact_ratio"] = 0.1  # still approaching: not an offset
    for row in rows:
        run.eval_rows.append(row)
        run.check_health()
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("fpctl train: warning: seed 43:")
    assert "0.128-0.200 m" in lines[0] and "steps 15000-35000" in lines[0] and "5 evaluations in a row" in lines[0]


def test_a_tiny_run_logs_the_steady_state_height_error(tmp_path):
    from fpctl.train import train

    tiny = SACSettings(steps=400, hidden1=16, hidden2=16, hidden3=8, learning_starts=100, eval_every=200,
                       eval_episodes=1, checkpoint_every=200, bf16=False, compile=False)
    train(tmp_path / "run", seed=1, settings=tiny)
    rows = list(csv.DictReader(io.StringIO((tmp_path / "run" / "evals.csv").read_text())))
    assert [r["step"] for r in rows] == ["200", "400"]
    assert all(0.0 <= float(r["ss_y_error"]) < 5.0 for r in rows)


def test_fig5_marks_the_runs_that_held_an_offset(tmp_path):
    pytest.importorskip("matplotlib")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fpctl.plots import _mark_height_offsets, training_figures

    runs = []
    for name, errors in (("healthy", [0.5, 0.1, *[0.01] * 8]), ("stuck", [0.01, 0.01, *[0.2] * 8])):
        folder = tmp_path / name
        folder.mkdir()
        (folder / "episodes.csv").write_text("step,episode,return,pos_error,force_error,contact_ratio,near_wall\n"
                                             "500,1,1.0,0.1,1.0,0.9,0\n")
        buf = io.StringIO()
        w = csv.DictWriter(buf, ["step", "return", "pos_error", "force_error", "contact_ratio", "ss_y_error"])
        w.writeheader()
        w.writerows({"return": 0.0, "pos_error": e, "force_error": 1.0} | r for r, e in zip(_rows(errors), errors))
        (folder / "evals.csv").write_text(buf.getvalue())
        runs.append(folder)
    evals = [list(csv.DictReader(io.StringIO((r / "evals.csv").read_text()))) for r in runs]
    fig, ax = plt.subplots()
    assert _mark_height_offsets(ax, runs, evals, 10) == 1
    assert len(ax.patches) == 1  # one shaded stretch: the stuck run's, from its 3rd evaluation to its last
    patch = ax.patches[0]
    assert (patch.get_x(), patch.get_x() + patch.get_width()) == (15000.0, 50000.0)
    plt.close(fig)
    paths = training_figures(runs, tmp_path / "figs")
    assert (tmp_path / "figs" / "fig5_greedy_eval.png") in paths


def test_train_seeds_reads_each_seeds_progress_and_health_from_its_logs(tmp_path):
    """``train_seeds``'s parent reads the workers' logs: each seed's last finished episode and evaluation go
    to ``on_step``, a held offset to ``on_warning`` once, and a row still being written is not read."""
    import threading

    from fpctl.train import EPISODE_FIELDS, EVAL_FIELDS, _Watch

    folder = tmp_path / "seed43"
    folder.mkdir()
    evals = _rows([0.01, *[0.2] * 6])
    (folder / "evals.csv").write_text(",".join(EVAL_FIELDS) + "\n" + "".join(
        f"{r['step']},3800,0.2,0.5,{r['contact_ratio']},{r['ss_y_error']}\n" for r in evals))
    (folder / "episodes.csv").write_text(",".join(EPISODE_FIELDS) + "\n" + "600,1,3790.5,0.19,0.6,0.95,0\n"
                                         + "1200,2,37")  # the second row is half written
    steps, lines = [], []
    watch = _Watch({43: folder}, lambda *a: steps.append(a), lines.append, threading.Event())
    watch.poll()
    watch.poll()
    assert len(lines) == 1 and lines[0].startswith("fpctl train: warning: seed 43:") and "10000-35000" in lines[0]
    seed, step, episode, evaluation = steps[-1]
    assert (seed, step, episode) == (43, 600, {"return": 3790.5, "contact": 0.95})
    assert evaluation["ss_y_error"] == 0.2 and evaluation["contact_ratio"] == 0.96

"""``fpctl plot compare DIR`` and ``fpctl plot robustness DIR``: the figures drawn again from a results folder."""

from __future__ import annotations

import csv
import fcntl
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from _cli import one_line_error

from fpctl.cli import main
from fpctl.plots import read_compare_folder
from fpctl.robustness import METRICS

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def compare_run(tmp_path_factory) -> Path:
    """A tiny ``fpctl compare`` results folder: two controllers, two episodes each."""
    out = tmp_path_factory.mktemp("cmp") / "cmp"
    assert main(["compare", "--controllers", "pid,hybrid", "--episodes", "2", "--workers", "1", "--quiet",
                 "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def robustness_run(tmp_path_factory) -> Path:
    """A tiny ``fpctl robustness`` results folder: one controller, one family at two magnitudes, one scenario."""
    out = tmp_path_factory.mktemp("rb") / "rb"
    assert main(["robustness", "--controllers", "pid", "--families", "delay", "--values", "delay=0,1",
                 "--scenarios", "wall_shift", "--episodes", "1", "--workers", "1", "--quiet", "--out", str(out)]) == 0
    return out


def _pixels(path: Path) -> np.ndarray:
    from PIL import Image

    assert path.read_bytes()[:8] == PNG
    with Image.open(path) as im:
        im.verify()  # a whole, valid PNG
    with Image.open(path) as im:
        return np.asarray(im.convert("RGBA"))


def _copy(folder: Path, tmp_path: Path, drop: str) -> Path:
    """A copy of ``folder`` without the figures matching ``drop``: what is redrawn there is drawn, not copied."""
    copy = tmp_path / folder.name
    shutil.copytree(folder, copy)
    for png in copy.glob(drop):
        png.unlink()
    return copy


# -- compare ------------------------------------------------------------------------------------------


def test_fig8_is_drawn_again_from_the_folders_files_as_the_compare_drew_it(compare_run, tmp_path, capsys):
    original = _pixels(compare_run / "fig8.png")
    copy = _copy(compare_run, tmp_path, "fig8.png")
    assert main(["plot", "compare", str(copy)]) == 0
    assert capsys.readouterr().out.split() == [str(copy / "fig8.png")]
    redrawn = _pixels(copy / "fig8.png")
    height, width = redrawn.shape[:2]
    assert 1200 <= width <= 2400 and 300 <= height <= 800 and width > 3 * height  # four panels side by side
    assert np.array_equal(redrawn, original)
    assert sorted(p.name for p in copy.parent.iterdir()) == ["cmp"]  # atomic: no temporary, no lock left


def test_fig8_follows_the_episodes_csv(compare_run, tmp_path):
    copy = _copy(compare_run, tmp_path, "fig8.png")
    rows = list(csv.DictReader((copy / "episodes.csv").read_text().splitlines()))
    kept = [r for r in rows if r["controller"] == "hybrid"]
    with (copy / "episodes.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(kept)
    assert main(["plot", "compare", str(copy)]) == 0
    assert not np.array_equal(_pixels(copy / "fig8.png"), _pixels(compare_run / "fig8.png"))  # one box a panel
    assert list(read_compare_folder(copy)) == ["hybrid"]


def test_the_values_read_are_the_episodes_the_summary_aggregates(compare_run):
    results = read_compare_folder(compare_run)
    summary = json.loads((compare_run / "summary.json").read_text())
    assert list(results) == list(summary["controllers"]) == ["pid", "hybrid"]
    for name, res in results.items():
        assert len(res.episodes) == summary["protocol"]["episodes"] == 2
        for m in ("pos_error", "force_error", "contact_ratio", "ret"):
            mean = summary["controllers"][name]["aggregates"][m]["mean"]
            assert np.mean([getattr(e, m) for e in res.episodes]) == pytest.approx(mean, rel=1e-12)


def test_out_elsewhere_leaves_the_results_folder_as_it_was(compare_run, tmp_path):
    before = {p.name: p.read_bytes() for p in compare_run.iterdir()}
    out = tmp_path / "figs"
    assert main(["plot", "compare", str(compare_run), "--out", str(out)]) == 0
    assert {p.name: p.read_bytes() for p in compare_run.iterdir()} == before
    assert [p.name for p in out.iterdir()] == ["fig8.png"]
    assert np.array_equal(_pixels(out / "fig8.png"), _pixels(compare_run / "fig8.png"))


def test_a_folder_that_is_not_a_compare_folder_is_one_line(compare_run, tmp_path, capsys):
    missing = tmp_path / "nowhere"
    one_line_error(capsys, ["plot", "compare", str(missing)], f"{missing}: no such folder")
    assert not missing.exists() and not list(tmp_path.glob(".*lock"))  # nothing made for a folder that is not
    empty = tmp_path / "empty"
    empty.mkdir()
    one_line_error(capsys, ["plot", "compare", str(empty)], f"{empty}: no episodes.csv, summary.json",
                   "fpctl compare --out")
    assert list(empty.iterdir()) == []
    run = tmp_path / "run"  # a training run folder has an episodes.csv too, of other columns
    run.mkdir()
    (run / "episodes.csv").write_text("episode,return,pos_error\n1,2.0,0.3\n")
    (run / "summary.json").write_text("{}")
    one_line_error(capsys, ["plot", "compare", str(run)], "episodes.csv: no column controller, force_error")
    (run / "episodes.csv").write_text("controller,pos_error,force_error,contact_ratio,ret\npid,0.1,x,0.2,3\n")
    one_line_error(capsys, ["plot", "compare", str(run)], "episodes.csv: line 2 is not a row of numbers")
    (run / "episodes.csv").write_bytes(b"\xff\xfe\x00")
    one_line_error(capsys, ["plot", "compare", str(run)], "episodes.csv: not a CSV file")
    one_line_error(capsys, ["plot", "compare", str(compare_run), str(run)], "give one results folder, got 2")


def test_a_compare_still_writing_the_folder_is_waited_for_not_raced(compare_run, tmp_path, capsys):
    copy = _copy(compare_run, tmp_path, "fig8.png")
    fd = os.open(tmp_path / f".{copy.name}.lock", os.O_RDWR | os.O_CREAT, 0o644)  # the lock compare --out holds
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.pwrite(fd, b"4242\n", 0)
        one_line_error(capsys, ["plot", "compare", str(copy)], "is being written by another fpctl process (pid 4242)")
    finally:
        os.close(fd)
    assert not (copy / "fig8.png").exists()


# -- robustness ---------------------------------------------------------------------------------------


def test_the_robustness_figures_are_drawn_again_as_the_sweep_drew_them(robustness_run, tmp_path, capsys):
    copy = _copy(robustness_run, tmp_path, "robustness_*.png")
    assert main(["plot", "robustness", str(copy)]) == 0
    names = [f"robustness_{m}.png" for m in METRICS]
    assert [Path(p).name for p in capsys.readouterr().out.split()] == names
    for name in names:
        redrawn = _pixels(copy / name)
        height, width = redrawn.shape[:2]
        assert 600 <= width <= 2000 and 300 <= height <= 1200  # two panels: the family and the scenario
        assert np.array_equal(redrawn, _pixels(robustness_run / name)), name


def test_the_robustness_figures_follow_the_report(robustness_run, tmp_path):
    copy = _copy(robustness_run, tmp_path, "robustness_*.png")
    report = json.loads((copy / "robustness.json").read_text())
    for row in report["rows"]:  # every return, and its interval, 500 higher
        for k in ("mean", "low", "high"):
            row["metrics"]["ret"][k] += 500.0
    (copy / "robustness.json").write_text(json.dumps(report))
    assert main(["plot", "robustness", str(copy), "--out", str(tmp_path / "figs")]) == 0
    same = {m: np.array_equal(_pixels(tmp_path / "figs" / f"robustness_{m}.png"),
                              _pixels(robustness_run / f"robustness_{m}.png")) for m in METRICS}
    assert same == {m: m != "ret" for m in METRICS}


def test_a_folder_that_is_not_a_robustness_folder_is_one_line(compare_run, robustness_run, tmp_path, capsys):
    one_line_error(capsys, ["plot", "robustness", str(compare_run)], "no robustness.json", "fpctl robustness --out")
    bad = tmp_path / "bad"
    bad.mkdir()
    report = json.loads((robustness_run / "robustness.json").read_text())
    for text, needle in [
        ("{not json", "robustness.json: not JSON"),
        ("[1, 2]", "robustness.json: not a JSON object"),
        (json.dumps({k: v for k, v in report.items() if k != "rows"}), "robustness.json: no rows (list)"),
        (json.dumps(report | {"rows": []}), "robustness.json: no rows"),
        (json.dumps(report | {"rows": [{**report["rows"][0], "metrics": {"ret": {}}}]}),
         "row 0 has no force_error, contact_ratio"),
        (json.dumps(report | {"families": {"delay": {"magnitudes": [0, 1]}}}), "family 'delay' has no label, nominal"),
    ]:
        (bad / "robustness.json").write_text(text)
        one_line_error(capsys, ["plot", "robustness", str(bad)], needle)
    assert sorted(p.name for p in bad.iterdir()) == ["robustness.json"]


def _evals(folder: Path, rows: list[tuple[int, float, float]]) -> Path:
    folder.mkdir(parents=True)
    lines = ["step,return,pos_error,force_error,contact_ratio,ss_y_error"]
    lines += [f"{s},{3000 + s / 1000},{p},{f},0.95,0.01" for s, p, f in rows]
    (folder / "evals.csv").write_text("\n".join(lines) + "\n")
    return folder


def test_learning_curves_are_the_mean_over_seeds_and_its_bootstrap_interval(tmp_path):
    """Each group's curve is the mean of its runs at the steps they all evaluated, inside its 95 % bootstrap
    interval (scipy's, as fpctl.metrics.mean_interval computes it), a collapsed interval for one run."""
    from scipy.stats import bootstrap

    from fpctl.plots import learning_curves

    a = _evals(tmp_path / "a", [(5000, 0.2, 1.0), (10000, 0.1, 0.5), (15000, 0.05, 0.4)])
    b = _evals(tmp_path / "b", [(5000, 0.4, 3.0), (10000, 0.3, 0.7)])
    c = _evals(tmp_path / "c", [(5000, 0.3, 2.0), (10000, 0.2, 0.9), (15000, 0.04, 0.6)])
    drawn = learning_curves({"two": [a, b, c], "one": [a]}, tmp_path / "curves.png", reference={"pos_error": 0.05})
    assert (tmp_path / "curves.png").read_bytes().startswith(PNG)
    assert drawn["two"]["steps"] == [5000, 10000] and drawn["one"]["steps"] == [5000, 10000, 15000]
    mean, low, high = drawn["two"]["pos_error"][0]
    assert mean == pytest.approx(0.3) and low < mean < high
    ref = bootstrap((np.array([0.2, 0.4, 0.3]),), np.mean, n_resamples=9999, method="percentile",
                    random_state=np.random.default_rng(0)).confidence_interval
    assert (low, high) == pytest.approx((ref.low, ref.high))
    assert drawn["two"]["ret"][1][0] == pytest.approx(3010.0)  # evals.csv's "return"
    assert drawn["one"]["force_error"][2] == (0.4, 0.4, 0.4)


def test_fpctl_plot_curves_draws_the_groups_and_refuses_bad_ones(tmp_path, capsys):
    a = _evals(tmp_path / "runs" / "a", [(5000, 0.2, 1.0)])
    b = _evals(tmp_path / "runs" / "b", [(5000, 0.4, 3.0)])
    out = tmp_path / "fig"
    assert main(["plot", "curves", f"mine={a},{b}", str(a), "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip() == str(out / "learning_curves.png")
    assert (out / "learning_curves.png").read_bytes().startswith(PNG)
    one_line_error(capsys, ["plot", "curves", f"x={tmp_path / 'nothing'}"], "no evals.csv")
    one_line_error(capsys, ["plot", "curves", f"x={a}", f"x={b}"], "the label 'x' is given twice")
    one_line_error(capsys, ["plot", "curves", "x="], "give LABEL=RUN,RUN")

"""The paper's Table 1 values sit beside a comparison only where it is the paper's protocol: its task, the
nominal plant, 30 episodes from seed 1000; elsewhere one line says why they are left out."""

from __future__ import annotations

import json

import pytest

from fpctl.cli import main

#: The paper's PID row as table1.md writes it (task §9's values).
PID_ROW = "| pid (paper) | 0.4473 | 17.32 | 0.0031 | -7219 |"


def _run(tmp_path, capsys, *extra: str, controllers: str = "pid") -> tuple[str, str, dict]:
    out = tmp_path / "cmp"
    assert main(["compare", "--controllers", controllers, "--quiet", "--workers", "1", "--out", str(out), *extra]) == 0
    return capsys.readouterr().out, (out / "table1.md").read_text(), json.loads((out / "summary.json").read_text())


@pytest.mark.parametrize("extra", [[], ["--episodes", "30", "--seed", "1000"], ["--scenario", "nominal"]])
def test_the_papers_protocol_shows_its_rows(tmp_path, capsys, extra):
    printed, md, summary = _run(tmp_path, capsys, *extra)
    assert md.count(PID_ROW) == 1 and "No pid (paper)" not in md
    assert "pid (paper)" in printed and "the paper's values in their own rows" in printed
    assert summary["paper_rows"] == {"shown": True}


@pytest.mark.parametrize(("extra", "why"), [
    (["--episodes", "10"], "this run: 10 episodes"),
    (["--seed", "1001"], "this run: from seed 1001"),
    (["--scenario", "randomized"], "this run: a plant other than the nominal (randomized)"),
    (["--plant-set", "wall.x=0.72"], "a plant other than the nominal (plant-set)"),  # even the nominal value
    (["--set", "wall.stiffness=5000"], "a task other than the paper's"),
    (["--episodes", "2", "--scenario", "payload"], "(payload), 2 episodes"),
])
def test_another_protocol_leaves_them_out_and_says_why(tmp_path, capsys, extra, why):
    printed, md, summary = _run(tmp_path, capsys, *extra)
    assert "(paper) |" not in md and "(paper) │" not in printed  # no such row, in the file or on the terminal
    for text in (md, " ".join(printed.split())):  # (the terminal may wrap the line)
        assert "No pid (paper) row: the paper's values are for 30 episodes from seed 1000" in text and why in text
    assert summary["paper_rows"]["shown"] is False and why in summary["paper_rows"]["why_not"]
    assert "their own rows" not in printed


def test_both_rows_are_named_and_a_run_without_them_says_nothing(tmp_path, capsys):
    printed, md, _ = _run(tmp_path, capsys, "--episodes", "1", controllers="pid,sac")
    assert "No pid (paper) and sac (paper) rows:" in md
    printed, md, summary = _run(tmp_path, capsys, "--episodes", "1", controllers="hybrid")
    assert "paper" not in md and "paper" not in printed  # nothing of the paper's to leave out
    assert summary["paper_rows"]["shown"] is False


def test_markdown_table_without_a_verdict_reads_the_protocol_from_the_results():
    from fpctl.compare import compare, markdown_table
    from fpctl.config import Config
    from fpctl.scenario import load_scenario, plant_overrides

    def table(**kw) -> str:
        return markdown_table(compare(["pid"], Config(), **kw))

    assert PID_ROW in table(episodes=30) and PID_ROW in table(episodes=30, scenario=load_scenario("nominal"))
    assert "(paper) |" not in table(episodes=10) and "this run: 10 episodes" in table(episodes=10)
    shifted = table(episodes=30, scenario=plant_overrides(["wall.x=0.74"]))
    assert "(paper) |" not in shifted and "a plant other than the nominal" in shifted

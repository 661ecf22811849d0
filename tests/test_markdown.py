"""Every Markdown file fpctl writes parses, with a real Markdown parser (markdown-it-py, GFM tables), as the
tables it claims: each table's header cells as written, and one cell per column in every row."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest
from markdown_it import MarkdownIt
from markdown_it.rules_block.table import escapedSplit

from fpctl import sweep
from fpctl.cli import main
from fpctl.compare import md_table

ROOT = Path(__file__).resolve().parents[1]
SHORT = ["--set", "task.duration=0.2"]
TABLE1 = ["controller", "pos err (m)", "force err (N)", "contact", "return", "1st contact (s)", "peak |F| (N)",
          "safety steps", "ss |y err| (m)", "ss F rms (N)", "mean |τ| (N m)"]
SCENARIO = ["controller", "force error (N)", "contact ratio", "position error (m)", "safety steps per episode",
            "return"]
FRONT = ["w_p", "pos err (m)", "force err (N)", "contact", "return", "safety steps", "training seeds", "train steps"]
VERSUS = ["w_p", "pos per-weight", "pos conditioned", "ratio", "force per-weight", "force conditioned", "ratio",
          "within 10 %", "within interval or 10 %"]


def _text(inline) -> str:
    """What a cell shows: its inline children's text, escapes resolved, emphasis dropped."""
    return "".join(c.content for c in inline.children if c.type in ("text", "text_special", "code_inline"))


def tables(text: str) -> list[dict]:
    """Every table of ``text`` as markdown-it parses it: ``header`` (cell texts), ``rows`` (cell texts, as the
    parser fills them to the header's width) and ``written`` (the number of cells each row's line holds)."""
    lines = text.splitlines()
    tokens = MarkdownIt("commonmark").enable("table").parse(text)
    found, covered, part = [], set(), None
    for i, tok in enumerate(tokens):
        if tok.type == "table_open":
            found.append({"header": [], "rows": [], "written": []})
            covered |= set(range(*tok.map))
        elif tok.type in ("thead_open", "tbody_open"):
            part = tok.type
        elif tok.type == "tr_open" and part == "tbody_open":
            cells = escapedSplit(lines[tok.map[0]].strip())
            found[-1]["written"].append(len(cells[1:-1] if cells[0] == "" and cells[-1] == "" else cells))
            found[-1]["rows"].append([])
        elif tok.type == "inline" and tokens[i - 1].type == "th_open":
            found[-1]["header"].append(_text(tok))
        elif tok.type == "inline" and tokens[i - 1].type == "td_open":
            found[-1]["rows"][-1].append(_text(tok))
    stray = [ln for n, ln in enumerate(lines) if ln.lstrip().startswith("|") and n not in covered]
    assert not stray, f"lines that look like a table's but are not in one: {stray}"
    return found


def check(text: str, headers: list[list[str]]) -> list[dict]:
    """``text``'s tables have these headers, in order, and every row one cell per column; the tables."""
    got = tables(text)
    assert [t["header"] for t in got] == headers
    for t in got:
        assert t["rows"], t["header"]
        assert t["written"] == [len(t["header"])] * len(t["rows"]), t
    return got


def test_the_checker_sees_a_broken_table():
    """The checks can fail: an unescaped pipe in a header makes no table, one in a row an extra cell."""
    with pytest.raises(AssertionError, match="not in one"):
        check("| a | peak |F| |\n|---|---|\n| 1 | 2 |\n", [["a", "peak |F|"]])
    with pytest.raises(AssertionError):
        check("| a | b |\n|---|---|\n| 1 | 2 | 3 |\n", [["a", "b"]])
    with pytest.raises(AssertionError):
        check("| a | b |\n|---|---|\n| 1 |\n", [["a", "b"]])
    check("\n".join(md_table(["a", "peak |F|"], [["x|y", "2"]])) + "\n", [["a", "peak |F|"]])
    with pytest.raises(ValueError, match="3 cells under 2 columns"):
        md_table(["a", "b"], [["1", "2", "3"]])


def test_the_markdown_files_are_these():
    """The files checked below are every ``.md`` fpctl's code names (a new one needs a test here)."""
    names = {m for p in (ROOT / "fpctl").rglob("*.py") for m in re.findall(r"[\"'/]([\w.-]+\.md)[\"']", p.read_text())}
    assert names == {"table1.md", "robustness.md", "pareto.md"}


def test_table1_renders_with_and_without_the_papers_rows(tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["compare", "--controllers", "pid,hybrid", "--quiet", "--workers", "1", "--out", str(out)]) == 0
    (t,) = check((out / "table1.md").read_text(), [TABLE1])
    assert [r[0] for r in t["rows"]] == ["pid", "pid (paper)", "hybrid"]
    assert t["rows"][1][1:5] == ["0.4473", "17.32", "0.0031", "-7219"]  # the paper's Table 1
    out = tmp_path / "short"
    assert main(["compare", "--controllers", "pid,mpc", "--episodes", "1", "--quiet", "--workers", "1", "--out",
                 str(out), *SHORT]) == 0
    text = (out / "table1.md").read_text()
    (t,) = check(text, [TABLE1])
    assert [r[0] for r in t["rows"]] == ["pid", "mpc"]
    assert "No pid (paper) row:" in text and "- mpc: solve time per step" in text


def test_robustness_md_renders(tmp_path, capsys):
    out = tmp_path / "rb"
    assert main(["robustness", "--controllers", "pid,hybrid", "--families", "payload,delay", "--values",
                 "payload=0,0.5", "--values", "delay=0,1", "--scenarios", "wall_shift", "--episodes", "1", "--workers",
                 "1", "--quiet", "--ctrl-set", "hybrid.k_v=30", "--out", str(out), *SHORT]) == 0
    got = check((out / "robustness.md").read_text(), [["payload (kg)", "pid", "hybrid"],
                                                      ["actuator delay (control steps of 10 ms)", "pid", "hybrid"],
                                                      SCENARIO])
    assert [r[0] for r in got[0]["rows"]] == ["0.0", "0.5"] and [r[0] for r in got[2]["rows"]] == ["pid", "hybrid"]
    assert re.fullmatch(r"\d+\.\d{3} / \d\.\d{3}", got[0]["rows"][1][2])


def test_the_shipped_robustness_report_renders():
    import json

    from fpctl import robustness
    from fpctl.scenario import FAMILIES

    report = json.loads((ROOT / "docs" / "robustness_run" / "robustness.json").read_text())
    ctrls = report["controllers"]
    check(robustness.markdown(report), [[f.label, *ctrls] for f in FAMILIES.values()] + [SCENARIO])


def test_pareto_md_renders(tmp_path, capsys):
    out = tmp_path / "mpc"
    assert main(["sweep", "pareto", "--controller", "mpc", "--weights", "0.3,0.7", "--episodes", "1", "--quiet",
                 "--workers", "1", "--out", str(out), *SHORT]) == 0
    (t,) = check((out / "pareto.md").read_text(), [FRONT])
    assert [r[0] for r in t["rows"]] in (["0.3 (knee)", "0.7"], ["0.3", "0.7 (knee)"])
    # every family and the comparison, from the shipped sweep's results
    for family in ("sac", "conditioned", "mpc"):
        for result in (ROOT / "rl" / "pareto" / family).glob("wp*_seed*/result.json"):
            (tmp_path / "all" / family / result.parent.name).mkdir(parents=True)
            shutil.copy(result, tmp_path / "all" / family / result.parent.name / "result.json")
    sweep.write_report(tmp_path / "all")
    got = check((tmp_path / "all" / "pareto.md").read_text(), [FRONT, FRONT, FRONT, VERSUS])
    assert [len(t["rows"]) for t in got] == [9, 9, 9, 9]

"""The README as a user reads it: its Python runs, its commands parse (the quick ones run), and its table's
numbers are what the command it names prints."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from fpctl.cli import build_parser, main

README = Path(__file__).resolve().parents[1] / "README.md"


def _blocks(language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", README.read_text(), flags=re.DOTALL)


DOCS = Path(__file__).resolve().parents[1] / "docs"


def _commands() -> list[list[str]]:
    """Every ``fpctl ...`` line of the README's bash blocks, as argv (comments dropped)."""
    lines = [line for block in _blocks("bash") for line in block.splitlines()]
    return [shlex.split(line, comments=True)[1:] for line in lines if line.startswith("fpctl ")]


def _doc_commands() -> list[list[str]]:
    """Every ``fpctl ...`` line of the docs' code blocks (``.. code-block:: bash``, indented)."""
    found = []
    for page in sorted(DOCS.glob("*.rst")):
        for line in page.read_text().splitlines():
            text = line.strip()
            if text.startswith("fpctl ") and line.startswith("   "):
                found.append(shlex.split(text, comments=True)[1:])
    return found


def test_the_python_blocks_run(capsys):
    blocks = _blocks("python")
    assert blocks
    for code in blocks:
        exec(compile(code, str(README), "exec"), {"__name__": "__readme__"})  # noqa: S102 - our own README
    assert capsys.readouterr().out.strip()


@pytest.mark.parametrize("argv", _commands() + _doc_commands(), ids=lambda a: " ".join(a)[:60])
def test_every_command_parses(argv):
    build_parser().parse_args(argv)  # an unknown option or a bad choice exits (2)


QUICK = {"model", "controllers", "scenarios", "episode"}


@pytest.mark.parametrize("argv", [a for a in _commands() if a[0] in QUICK], ids=lambda a: " ".join(a)[:60])
def test_the_quick_commands_run(argv, capsys):
    assert main(argv) == 0, capsys.readouterr().err


def _shown(text: str) -> float:
    return float(text.replace("−", "-"))


def _matches(value: float, shown: str) -> bool:
    """``shown`` is ``value`` rounded to the digits it shows."""
    decimals = len(shown.split(".")[1]) if "." in shown else 0
    return abs(value - _shown(shown)) <= 0.5 * 10.0 ** -decimals + 1e-12


def test_the_table_is_what_make_demo_prints():
    from fpctl.compare import compare
    from fpctl.config import Config

    text = README.read_text()
    table = text[text.index("| controller | pos err (m) | force err (N) | contact ratio | return |"):]
    rows = {}
    for line in table.splitlines()[2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows[cells[0]] = cells[1:]
    assert set(rows) >= {"pid", "impedance", "hybrid", "mpc", "sac"}
    # The command the README names (make demo's): --sac-seeds 42,43,44
    got = compare(["pid", "impedance", "hybrid", "mpc", "sac"], Config(), episodes=30,
                  sac_seeds=[42, 43, 44], workers=2)
    for name, res in got.items():
        a = res.aggregates
        for metric, shown in zip(("pos_error", "force_error", "contact_ratio", "ret"), rows[name]):
            assert _matches(a[metric].mean, shown), (name, metric, a[metric].mean, shown)
    # ... and the seed-42 policy alone, which a plain `fpctl compare` runs
    m = re.search(r"the best of the three \(([\d.]+) m, ([\d.]+) N, contact ([\d.]+),\s+return (\d+)\)", text)
    assert m, "the README's seed-42 numbers"
    alone = compare(["sac"], Config(), episodes=30)["sac"].aggregates
    for metric, shown in zip(("pos_error", "force_error", "contact_ratio", "ret"), m.groups()):
        assert _matches(alone[metric].mean, shown), (metric, alone[metric].mean, shown)

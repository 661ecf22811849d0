"""The release's records agree: the package's version, CITATION.cff's, the CHANGELOG's latest released section and
its date, and the paper's title wherever it is named."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TITLE = ("Multi-Objective Force-Position Control in Collaborative Robotic Systems via Model-Free Deep Policy "
         "Networks")


def _cff(key: str, text: str) -> str:
    found = re.search(rf'^{key}: "?([^"\n]+)"?$', text, flags=re.MULTILINE)
    assert found, f"CITATION.cff has no top-level {key}"
    return found.group(1)


def test_versions_and_dates_agree():
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    cff = (ROOT / "CITATION.cff").read_text()
    sections = re.findall(r"^## \[([^\]]+)\](?: — (\S+))?", (ROOT / "CHANGELOG.md").read_text(), flags=re.MULTILINE)
    released = [(v, d) for v, d in sections if v != "Unreleased"]
    assert sections[0][0] == "Unreleased" and released, sections
    latest, date = released[0]
    assert re.fullmatch(r"\d{4}-\d{2}-\d{2}", date), f"[{latest}] has no date: {date!r}"
    assert _cff("version", cff) == latest
    assert _cff("date-released", cff) == date
    # The package is at the latest release or past it, never behind.
    as_tuple = [int(x) for x in re.match(r"(\d+)\.(\d+)\.(\d+)", version).groups()]
    assert as_tuple >= [int(x) for x in latest.split(".")], (version, latest)


def test_the_paper_has_one_title():
    assert f'title: "{TITLE}"' in (ROOT / "CITATION.cff").read_text()
    for page in ("README.md", "docs/index.rst"):
        text = " ".join((ROOT / page).read_text().split())
        assert TITLE in text, page
    cff = (ROOT / "CITATION.cff").read_text()
    assert "the paper's authors" not in cff  # no placeholder presented as names

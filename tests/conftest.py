"""Shared fixtures."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[2] / "shared"
GOLDEN = SHARED / "reference" / "golden_rollouts.json"


@pytest.fixture(scope="session")
def golden() -> dict:
    if not GOLDEN.is_file():
        pytest.skip(f"golden rollouts not found at {GOLDEN}")
    return json.loads(GOLDEN.read_text())


# Property-based tests explore the same examples on every run, so CI is reproducible.
from hypothesis import settings as _hsettings  # noqa: E402

_hsettings.register_profile("fpctl", derandomize=True, deadline=None)
_hsettings.load_profile("fpctl")

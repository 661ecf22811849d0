"""Shared fixtures."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

#: Three 500-step rollouts of the task produced by an implementation written independently of fpctl
#: (free-space motion; approach, press and track; slamming into the wall past the force clip): each start,
#: the actions, and after every step the observation, the reward and F_x.
GOLDEN = Path(__file__).resolve().parent / "data" / "golden_rollouts.json"


@pytest.fixture(scope="session")
def golden() -> dict:
    if not GOLDEN.is_file():
        pytest.skip(f"golden rollouts not found at {GOLDEN}")
    return json.loads(GOLDEN.read_text())


# Property-based tests explore the same examples on every run, so CI is reproducible.
from hypothesis import settings as _hsettings  # noqa: E402

_hsettings.register_profile("fpctl", derandomize=True, deadline=None)
_hsettings.load_profile("fpctl")

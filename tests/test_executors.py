"""The cached job runner that ``fpctl sweep`` and ``fpctl robustness`` share (:func:`fpctl.executors.run_cached`)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pytest

from fpctl.executors import run_cached

RAN: list[int] = []


@dataclass(frozen=True)
class Square:
    """A job: the square of ``x``, kept in ``<out>/<x>.json``."""

    x: int
    out: str
    version: int = 1

    @property
    def path(self) -> Path:
        return Path(self.out) / f"{self.x}.json"

    def key(self) -> dict:
        return {"x": self.x, "version": self.version}


def squares(unit: list[Square]) -> list[dict]:
    RAN.extend(j.x for j in unit)
    return [{"job": j.key(), "value": j.x * j.x} for j in unit]


def test_only_the_jobs_without_their_own_result_run_and_every_result_is_returned_in_order(tmp_path):
    RAN.clear()
    jobs = [Square(x, str(tmp_path)) for x in (3, 1, 2)]
    seen = []
    first = run_cached(jobs, squares, workers=1, on_done=lambda job, r: seen.append(job.x))
    assert [r["value"] for r in first] == [9, 1, 4] and RAN == [3, 1, 2] and seen == [3, 1, 2]
    assert json.loads((tmp_path / "2.json").read_text()) == {"job": {"x": 2, "version": 1}, "value": 4}
    RAN.clear()
    (tmp_path / "1.json").write_text("{not json")  # a broken file: its job runs again
    (tmp_path / "3.json").write_text(json.dumps({"job": {"x": 3, "version": 0}, "value": 0}))  # another job's
    seen.clear()
    again = run_cached(jobs, squares, workers=1, on_done=lambda job, r: seen.append(job.x))
    assert again == first and sorted(RAN) == [1, 3]
    assert seen == [2, 3, 1]  # the reused first, then the ones run, in the order they ran


def test_units_run_together_in_the_order_given_and_a_normaliser_reads_old_keys(tmp_path):
    RAN.clear()
    jobs = [Square(x, str(tmp_path)) for x in range(5)]
    units = []

    def grouped(pending: list[Square]) -> list[list[int]]:
        units.append([j.x for j in pending])
        return [[4, 3], [0], [1, 2]]

    out = run_cached(jobs, squares, workers=1, units=grouped)
    assert units == [[0, 1, 2, 3, 4]] and RAN == [4, 3, 0, 1, 2] and [r["value"] for r in out] == [0, 1, 4, 9, 16]
    RAN.clear()
    newer = [Square(x, str(tmp_path), version=2) for x in range(5)]
    assert [r["value"] for r in run_cached(newer, squares, workers=1)] == [0, 1, 4, 9, 16] and len(RAN) == 5
    RAN.clear()

    def old_is_new(key: dict) -> dict:
        return {**key, "version": 1}

    run_cached(jobs, squares, workers=1, normalise=old_is_new)
    assert RAN == []  # version 2's results read as version 1's through the normaliser


def test_a_result_that_is_not_strict_json_is_refused_and_nothing_half_written_is_left(tmp_path):
    def nan(unit: list[Square]) -> list[dict]:
        return [{"job": j.key(), "value": float("nan")} for j in unit]

    with pytest.raises(ValueError, match="Out of range float"):
        run_cached([Square(1, str(tmp_path))], nan, workers=1)
    assert list(tmp_path.iterdir()) == []

"""The earliest-contact bound: no controller touches the wall sooner than the minimum-time solution."""

from __future__ import annotations

import math

import pytest

from fpctl.bounds import contact_ratio_bound, min_time_to_wall
from fpctl.compare import evaluate
from fpctl.config import Config


def test_no_controller_beats_the_minimum_time_bound():
    cfg = Config()
    seeds = [1011]  # the start whose first local optimum is not the global one
    bound = contact_ratio_bound(seeds, cfg, intervals=30)
    assert bound.seeds == tuple(seeds)
    for i, s in enumerate(seeds):
        for name in ("hybrid", "impedance"):
            ep = evaluate(name, cfg, episodes=1, seed=s).episodes[0]
            assert ep.first_contact_time >= bound.min_time[i] - cfg.task.dt
            assert ep.contact_ratio <= bound.contact_ratio[i]
    # 1 - (ceil(T/dt) - 1) / 500 by construction
    for t, r in zip(bound.min_time, bound.contact_ratio):
        assert r == pytest.approx(1 - (math.ceil(t / cfg.task.dt) - 1) / cfg.task.n_steps)
        assert 0.05 < t < 0.5


def test_a_slower_arrival_or_a_farther_wall_takes_longer():
    free = min_time_to_wall(seed=1000, intervals=20)
    safe = min_time_to_wall(seed=1000, max_impact_speed=0.92 * 60 / 50, intervals=20)
    assert safe > free
    farther = min_time_to_wall(seed=1000, config=Config().with_overrides(["wall.x=0.8"]), intervals=20)
    assert farther > free
    # joint speeds within 10 % of the URDF's 30 rad/s; drives on the arm bound them at 110 % by default
    slow = min_time_to_wall(seed=1000, intervals=20, joint_speed=0.1)
    assert slow > free
    driven = Config().with_overrides(["actuator.speed_limit=true"])
    assert min_time_to_wall(seed=1000, config=driven, intervals=20, joint_speed=0) == pytest.approx(free)
    assert min_time_to_wall(seed=1000, config=driven, intervals=20) >= free - 1e-9
    with pytest.raises(ValueError, match="exactly one of seed and q0"):
        min_time_to_wall()

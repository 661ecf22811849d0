"""Metrics on hand-built rollouts (SPEC §7)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fpctl.config import Config
from fpctl.metrics import Aggregate, Rollout, aggregate, aggregate_seeds, episode_metrics


def _rollout(n=500, **kw):
    base = dict(x=np.full(n, 0.72), y=np.full(n, 0.26), F_x=np.full(n, -15.0), reward=np.ones(n),
                tau=np.zeros((n, 2)), dt=0.01)
    base.update(kw)
    return Rollout(**base)


def test_perfect_episode():
    m = episode_metrics(_rollout())
    assert (m.pos_error, m.force_error, m.contact_ratio, m.ret) == (0.0, 0.0, 1.0, 500.0)
    assert m.first_contact_time == pytest.approx(0.01) and m.safety_steps == 0
    assert m.ss_y_error == 0.0 and m.ss_force_rms == 0.0 and math.isnan(m.solve_time_median)


def test_hand_computed_episode():
    n = 500
    x = np.full(n, 0.72)
    x[:100] = 0.72 - 0.3  # 1 s in free space, 0.3 m short of the wall
    fx = np.full(n, -16.0)
    fx[:100] = 0.0
    fx[100:110] = -0.4  # touching, but under the 0.5 N contact threshold
    fx[200] = -58.0  # one step over the safety limit 0.92 * 60 = 55.2 N
    y = np.full(n, 0.26)
    y[-200:] = 0.28  # 2 cm too high for the last 2 s
    tau = np.tile([3.0, 4.0], (n, 1))  # |tau| = 5
    st = np.linspace(0.0, 1.0, n)
    m = episode_metrics(_rollout(x=x, F_x=fx, y=y, tau=tau, solve_time=st))
    pos = (100 * 0.3 + 200 * 0.02) / 500
    assert m.pos_error == pytest.approx(pos)
    contact = 500 - 110
    assert m.contact_ratio == pytest.approx(contact / 500)
    assert m.force_error == pytest.approx(((contact - 1) * 1.0 + 43.0) / contact)
    assert m.first_contact_time == pytest.approx(1.11)  # step 110 ends at 1.11 s
    assert m.peak_force == 58.0 and m.safety_steps == 1
    assert m.ss_y_error == pytest.approx(0.02) and m.ss_force_rms == pytest.approx(1.0)
    assert m.mean_torque == pytest.approx(5.0)
    assert m.solve_time_median == pytest.approx(0.5) and m.solve_time_p99 == pytest.approx(0.99)


def test_no_contact_scores_target_force():
    m = episode_metrics(_rollout(F_x=np.zeros(500), x=np.full(500, 0.5)))
    assert m.force_error == 15.0 and m.contact_ratio == 0.0 and math.isnan(m.first_contact_time)
    assert m.ss_force_rms == 15.0


def test_target_and_config_are_used():
    cfg = Config().with_overrides(["wall.x=0.8", "task.target_force=-10"])
    m = episode_metrics(_rollout(x=np.full(500, 0.8), y=np.full(500, 0.3)), cfg, target_y=0.3)
    assert m.pos_error == 0.0 and m.force_error == pytest.approx(5.0)


def test_aggregate():
    eps = [episode_metrics(_rollout(F_x=np.full(500, -15.0 - k))) for k in range(5)]
    agg = aggregate(eps)
    fe = agg["force_error"]
    assert (fe.mean, fe.median, fe.iqr, fe.n) == (2.0, 2.0, 2.0, 5)
    assert fe.std == pytest.approx(np.std([0, 1, 2, 3, 4]))
    assert Aggregate.of([math.nan]).n == 0
    with pytest.raises(ValueError):
        aggregate([])


def test_aggregate_seeds_bootstrap():
    per_seed = {s: [episode_metrics(_rollout(F_x=np.full(500, -15.0 - s)))] for s in range(4)}
    agg = aggregate_seeds(per_seed)["force_error"]
    assert agg.mean == pytest.approx(1.5) and agg.per_seed == (0.0, 1.0, 2.0, 3.0)
    assert 0.0 <= agg.low < 1.5 < agg.high <= 3.0
    one = aggregate_seeds({42: per_seed[1]})["force_error"]
    assert one.mean == one.low == one.high == 1.0


def test_every_metric_of_an_episode_is_in_the_one_catalogue_and_the_tables_read_it():
    """One catalogue of names, headings, units and formats: every :class:`EpisodeMetrics` field is in it, and
    compare's headers, robustness's labels and Fig. 8's axes are its entries."""
    from dataclasses import fields

    from fpctl import compare, plots, robustness
    from fpctl.metrics import CATALOGUE, METRIC_UNITS, EpisodeMetrics

    assert set(CATALOGUE) == {f.name for f in fields(EpisodeMetrics)}
    assert METRIC_UNITS == {n: m.unit for n, m in CATALOGUE.items()}
    assert compare.HEADERS[1:] == [CATALOGUE[m].column for m in compare.TABLE_METRICS]
    assert compare.COMPACT_HEADERS == ["controller", "pos err (m)", "force err (N)", "contact", "return", "safety"]
    assert robustness.LABELS == {m: CATALOGUE[m].title for m in robustness.METRICS}
    assert [label for _, label, _ in plots.FIG8_METRICS] == ["position error (m)", "force error (N)",
                                                            "contact ratio", "return"]
    assert CATALOGUE["pos_error"].format(0.012345) == "0.0123" and CATALOGUE["ret"].format(3845.4) == "3845"
    assert CATALOGUE["force_error"].format(None) == CATALOGUE["force_error"].format(float("nan")) == "–"
    assert robustness.fmt({"mean": 0.5}, "safety_steps") == "0.50" and robustness.fmt(None, "ret") == "–"

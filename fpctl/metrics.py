"""Per-episode metrics and their aggregates (task §7).

A :class:`Rollout` records, at the end of every control step, what the metrics
need. :func:`episode_metrics` turns it into an :class:`EpisodeMetrics`;
:func:`aggregate` summarises many episodes (mean, std, median, IQR) and
:func:`aggregate_seeds` many training seeds (mean of per-seed means with a 95 %
bootstrap interval, :func:`scipy.stats.bootstrap`).

>>> import numpy as np
>>> from fpctl.metrics import Rollout, episode_metrics
>>> n = 4
>>> ro = Rollout(x=np.full(n, 0.72), y=np.full(n, 0.26), F_x=np.array([0.0, -14.0, -15.0, -16.0]),
...              reward=np.ones(n), tau=np.zeros((n, 2)), dt=0.01)
>>> m = episode_metrics(ro)
>>> m.pos_error, m.force_error, m.contact_ratio, m.ret
(0.0, 0.6666666666666666, 0.75, 4.0)
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from fpctl.config import Config

__all__ = [
    "CATALOGUE",
    "METRIC_UNITS",
    "OFFSET_CONTACT",
    "OFFSET_EVALS",
    "OFFSET_HEIGHT",
    "Aggregate",
    "EpisodeMetrics",
    "Metric",
    "Rollout",
    "SeedAggregate",
    "aggregate",
    "aggregate_seeds",
    "episode_metrics",
    "height_offsets",
    "mean_interval",
]


@dataclass
class Rollout:
    """One recorded episode, sampled at the end of each control step.

    Attributes
    ----------
    x, y : numpy.ndarray, shape (T,)
        End-effector position (m).
    F_x : numpy.ndarray, shape (T,)
        Wall force on the end effector along x (N), ``<= 0``.
    reward : numpy.ndarray, shape (T,)
        Reward of each step.
    tau : numpy.ndarray, shape (T, n)
        Applied joint torque (N m; with ``actuator.speed_limit``, what the drives are given).
    dt : float
        Control period (s).
    solve_time : numpy.ndarray, optional
        Controller's computation time per step (s), for controllers that optimise.
    q, v : numpy.ndarray, optional, shape (T, 2)
        Joint angles (rad) and velocities (rad/s), for plots.
    """

    x: np.ndarray
    y: np.ndarray
    F_x: np.ndarray
    reward: np.ndarray
    tau: np.ndarray
    dt: float
    solve_time: np.ndarray | None = None
    q: np.ndarray | None = None
    v: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def t(self) -> np.ndarray:
        """Time at the end of each step (s)."""
        return (np.arange(len(self.x)) + 1) * self.dt


@dataclass(frozen=True)
class Metric:
    """How a metric is named and shown, wherever it is: the one catalogue (:data:`CATALOGUE`).

    Attributes
    ----------
    name : str
        The :class:`EpisodeMetrics` field (a column of ``episodes.csv``).
    title : str
        Its name with its unit, for a figure's axis or a report's column (``"position error (m)"``).
    column : str
        Its heading in ``fpctl compare``'s wide table (``"pos err (m)"``).
    compact : str
        Its heading in the compact table (default: ``column``).
    unit : str
        SI unit (``""``: none).
    fmt : str
        The tables' fixed format of a mean (``".4f"``).
    """

    name: str
    title: str
    column: str
    unit: str
    fmt: str
    compact: str = ""

    @property
    def compact_column(self) -> str:
        """The compact table's heading."""
        return self.compact or self.column

    def format(self, value: float | None) -> str:
        """``value`` in :attr:`fmt`; ``–`` for none (``None`` or NaN)."""
        if value is None or not math.isfinite(value):
            return "–"
        return f"{value:{self.fmt}}"


#: Every metric of an episode, by name: its headings, unit and format (compare, robustness, plots, sweep).
CATALOGUE: dict[str, Metric] = {m.name: m for m in (
    Metric("pos_error", "position error (m)", "pos err (m)", "m", ".4f"),
    Metric("force_error", "force error (N)", "force err (N)", "N", ".3f"),
    Metric("contact_ratio", "contact ratio", "contact", "", ".3f"),
    Metric("ret", "return", "return", "", ".0f"),
    Metric("first_contact_time", "first contact time (s)", "1st contact (s)", "s", ".3f"),
    Metric("peak_force", "peak wall force (N)", "peak |F| (N)", "N", ".2f"),
    Metric("safety_steps", "safety steps per episode", "safety steps", "steps", ".2f", compact="safety"),
    Metric("ss_y_error", "steady-state height error (m)", "ss |y err| (m)", "m", ".4f"),
    Metric("ss_force_rms", "steady-state force error, rms (N)", "ss F rms (N)", "N", ".3f"),
    Metric("mean_torque", "mean torque norm (N m)", "mean |τ| (N m)", "N m", ".3f"),
    Metric("solve_time_median", "solve time per step, median (s)", "solve median (s)", "s", ".3g"),
    Metric("solve_time_p99", "solve time per step, 99th percentile (s)", "solve p99 (s)", "s", ".3g"),
)}

#: Each metric's SI unit (``""``: none), from :data:`CATALOGUE`.
METRIC_UNITS = {m.name: m.unit for m in CATALOGUE.values()}


@dataclass(frozen=True)
class EpisodeMetrics:
    """The task §7 metrics of one episode.

    Attributes
    ----------
    pos_error : float
        Mean of ``‖p_ee - p*‖`` with ``p* = (x_wall, y*)`` (m).
    force_error : float
        Mean ``|F_x - F_x*|`` over contact steps (N); ``|F_x*|`` without contact.
    contact_ratio : float
        Fraction of steps in contact.
    ret : float
        Sum of rewards (the episode's return).
    first_contact_time : float
        Time of the first contact step (s); NaN without contact.
    peak_force : float
        Largest ``|F_x|`` (N).
    safety_steps : int
        Steps with ``|F_x|`` over the safety limit ``0.92 F_max``.
    ss_y_error : float
        Steady state (last 2 s): mean ``|y* - y_ee|`` (m).
    ss_force_rms : float
        Steady state (last 2 s): RMS of ``F_x - F_x*`` over all its steps (N);
        a step out of contact counts with ``F_x = 0``.
    mean_torque : float
        Mean ``‖τ‖`` (N m).
    solve_time_median, solve_time_p99 : float
        Controller computation time per step (s); NaN when not recorded.
    """

    pos_error: float
    force_error: float
    contact_ratio: float
    ret: float
    first_contact_time: float
    peak_force: float
    safety_steps: int
    ss_y_error: float
    ss_force_rms: float
    mean_torque: float
    solve_time_median: float = math.nan
    solve_time_p99: float = math.nan

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


def episode_metrics(rollout: Rollout, config: Config | None = None, target_y: float | None = None,
                    steady_state: float = 2.0) -> EpisodeMetrics:
    """The metrics of one recorded episode.

    Parameters
    ----------
    rollout : Rollout
        The episode.
    config : Config, optional
        The task (wall position, targets, contact threshold, safety limit). Default: the task's defaults.
    target_y : float, optional
        The episode's target height (m); default ``config.task.target_y``.
    steady_state : float, default 2.0
        Length of the final window for the steady-state metrics (s).
    """
    cfg = config or Config()
    t, w, r = cfg.task, cfg.wall, cfg.reward
    y_star = t.target_y if target_y is None else target_y
    x, y, fx = (np.asarray(a, dtype=float) for a in (rollout.x, rollout.y, rollout.F_x))
    n = len(x)
    if n == 0:
        raise ValueError("rollout is empty")
    contact = np.abs(fx) > t.contact_threshold
    pos = np.hypot(x - w.x, y - y_star)
    ferr = float(np.mean(np.abs(fx[contact] - t.target_force))) if contact.any() else abs(t.target_force)
    first = float(rollout.t[np.argmax(contact)]) if contact.any() else math.nan
    k = max(1, int(round(steady_state / rollout.dt)))
    tail = slice(max(0, n - k), n)
    st = rollout.solve_time
    return EpisodeMetrics(
        pos_error=float(pos.mean()),
        force_error=ferr,
        contact_ratio=float(contact.mean()),
        ret=float(np.sum(rollout.reward)),
        first_contact_time=first,
        peak_force=float(np.max(np.abs(fx))),
        safety_steps=int(np.sum(np.abs(fx) > r.safety_fraction * w.f_max)),
        ss_y_error=float(np.mean(np.abs(y_star - y[tail]))),
        ss_force_rms=float(np.sqrt(np.mean((fx[tail] - t.target_force) ** 2))),
        mean_torque=float(np.mean(np.linalg.norm(np.asarray(rollout.tau, dtype=float), axis=1))),
        solve_time_median=float(np.median(st)) if st is not None and len(st) else math.nan,
        solve_time_p99=float(np.percentile(st, 99)) if st is not None and len(st) else math.nan,
    )


@dataclass(frozen=True)
class Aggregate:
    """Summary of one metric over episodes: mean, std (ddof=0), median, IQR, count."""

    mean: float
    std: float
    median: float
    iqr: float
    n: int

    @classmethod
    def of(cls, values: Any) -> Aggregate:
        a = np.asarray(values, dtype=float)
        a = a[np.isfinite(a)]
        if a.size == 0:
            return cls(math.nan, math.nan, math.nan, math.nan, 0)
        q75, q25 = np.percentile(a, [75, 25])
        return cls(float(a.mean()), float(a.std()), float(np.median(a)), float(q75 - q25), int(a.size))


def aggregate(episodes: list[EpisodeMetrics]) -> dict[str, Aggregate]:
    """Each metric's :class:`Aggregate` over ``episodes`` (NaNs, e.g. no contact, are left out)."""
    if not episodes:
        raise ValueError("no episodes to aggregate")
    return {f.name: Aggregate.of([getattr(e, f.name) for e in episodes]) for f in fields(EpisodeMetrics)}


@dataclass(frozen=True)
class SeedAggregate:
    """Over training seeds: the mean of per-seed means and its 95 % bootstrap interval."""

    mean: float
    low: float
    high: float
    per_seed: tuple[float, ...]


def mean_interval(values: Any, confidence: float = 0.95, n_resamples: int = 9999,
                  seed: int = 0) -> tuple[float, float, float]:
    """The mean of the finite ``values`` and its percentile-bootstrap interval: ``(mean, low, high)``.

    NaN for no finite value; the interval collapses to the mean when fewer than two values differ.
    """
    from scipy.stats import bootstrap

    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return math.nan, math.nan, math.nan
    m = float(a.mean())
    if a.size < 2 or np.all(a == a[0]):
        return m, m, m
    res = bootstrap((a,), np.mean, confidence_level=confidence, n_resamples=n_resamples, method="percentile",
                    random_state=np.random.default_rng(seed))
    return m, float(res.confidence_interval.low), float(res.confidence_interval.high)


def aggregate_seeds(per_seed: dict[Any, list[EpisodeMetrics]], confidence: float = 0.95,
                    n_resamples: int = 9999, seed: int = 0) -> dict[str, SeedAggregate]:
    """Aggregate over seeds (task §7): mean of per-seed means, bootstrap CI of that mean.

    With a single seed the interval collapses to the mean.
    """
    if not per_seed:
        raise ValueError("no seeds to aggregate")
    out = {}
    for f in fields(EpisodeMetrics):
        means = np.array([Aggregate.of([getattr(e, f.name) for e in eps]).mean for eps in per_seed.values()])
        means = means[np.isfinite(means)]
        m, lo, hi = mean_interval(means, confidence, n_resamples, seed)
        out[f.name] = SeedAggregate(m, lo, hi, tuple(float(v) for v in means))
    return out


#: A greedy policy holds a height offset when, for :data:`OFFSET_EVALS` evaluations in a row during training,
#: it keeps contact (contact ratio at least :data:`OFFSET_CONTACT`) with a steady-state height error (last 2 s)
#: above :data:`OFFSET_HEIGHT` (m): it presses the wall at the wrong height and has stopped moving towards y*.
OFFSET_HEIGHT = 0.03
#: Evaluations in a row (see :data:`OFFSET_HEIGHT`); at the default period, 25,000 training steps.
OFFSET_EVALS = 5
#: The contact ratio from which an evaluation counts as pressing the wall (see :data:`OFFSET_HEIGHT`).
OFFSET_CONTACT = 0.8


def height_offsets(evals: list[dict[str, Any]], height: float = OFFSET_HEIGHT, n: int = OFFSET_EVALS,
                   contact: float = OFFSET_CONTACT) -> list[tuple[int, int]]:
    """The stretches of a training run's greedy evaluations in which its policy holds a height offset.

    Parameters
    ----------
    evals : list of dict
        The evaluations in order (``evals.csv``'s rows): each with ``ss_y_error`` and
        ``contact_ratio`` (strings or numbers); rows without ``ss_y_error`` (logs
        written before it was recorded) never count.
    height, n, contact
        The rule (:data:`OFFSET_HEIGHT`, :data:`OFFSET_EVALS`, :data:`OFFSET_CONTACT`).

    Returns
    -------
    list of (first, last)
        Indices into ``evals`` of each stretch of at least ``n`` evaluations in a row
        in contact with a steady-state height error above ``height``.

    Examples
    --------
    >>> rows = [{"ss_y_error": e, "contact_ratio": 0.95} for e in (0.2, 0.2, 0.01, 0.2, 0.2, 0.2)]
    >>> height_offsets(rows, n=3)
    [(3, 5)]
    """
    def stuck(row: dict[str, Any]) -> bool:
        try:
            return float(row["ss_y_error"]) > height and float(row["contact_ratio"]) >= contact
        except (KeyError, TypeError, ValueError):
            return False

    out, start = [], None
    for i, row in enumerate([*evals, {}]):  # the sentinel closes a stretch that runs to the end
        if stuck(row):
            start = i if start is None else start
            continue
        if start is not None and i - start >= n:
            out.append((start, i - 1))
        start = None
    return out

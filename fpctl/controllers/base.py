"""The controller interface: shared checks once, the control law in subclasses."""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from fpctl.config import Config, Settings, load_settings
from fpctl.errors import FpctlError
from fpctl.model import ArmModel, arm_from_config, arm_name
from fpctl.observation import Layout

__all__ = ["Controller", "ControllerError", "ForceTare", "State", "WallEstimate"]


class ControllerError(FpctlError, ValueError):
    """A controller is unknown, misconfigured, or produced an invalid action."""


@dataclass(frozen=True)
class State:
    """What a model-based controller reconstructs from the observation (SI units)."""

    q: np.ndarray
    v: np.ndarray
    F_x: float
    F_y: float
    y_err: float
    d_wall: float
    contact: bool


class Controller:
    """Base class: ``reset()`` per episode, ``act(obs) -> action in [-1, 1]^n`` (``n`` joints).

    Subclasses set ``name`` and ``Settings`` and write :meth:`_act` (returning a
    joint torque in N m, or an action with ``returns_torque = False``) and, if they
    keep state across steps, :meth:`_reset`. The base class checks the observation
    once, rejects non-finite outputs, saturates to the effort limits, and times
    every call (``solve_times``, s).

    Parameters
    ----------
    config : Config
        The task (wall, targets, timing); the arm comes from its URDF.
    settings : None, path, dict or Settings
        The controller's own settings (:func:`fpctl.config.load_settings`); None: the arm's shipped ones, or,
        for an arm without them, those its ``Settings`` class designs for it (:meth:`fpctl.config.Settings.design`).
    """

    name: ClassVar[str] = "controller"
    Settings: ClassVar[type[Settings]] = Settings
    returns_torque: ClassVar[bool] = True
    optimises: ClassVar[bool] = False
    #: Trained with a seed: ``fpctl compare --sac-seeds`` evaluates one per training seed.
    trained: ClassVar[bool] = False
    #: :meth:`state` removes the force sensor's offset, measured away from the wall (:class:`ForceTare`).
    tares_force: ClassVar[bool] = False
    #: How ``fpctl tune`` says it tuned this controller (its provenance's ``method``; empty: the default text,
    #: designed gains and a searched approach).
    search_method: ClassVar[str] = ""
    #: The settings :meth:`settings_for_weight` sets: each sweep point records their values (empty: those
    #: that differ from the settings it was given).
    weighted_settings: ClassVar[tuple[str, ...]] = ()
    #: A reference row told each episode's simulated plant (:meth:`tell_plant`), not a controller a robot
    #: could run: the tables mark it as a bound.
    oracle: ClassVar[bool] = False
    #: Whose shipped settings it loads (``baselines/<name>.toml``); empty: its own name's (:meth:`settings_key`).
    settings_name: ClassVar[str] = ""

    def __init__(self, config: Config | None = None, settings: Any = None) -> None:
        self.config = config if config is not None else Config()
        self.settings, self.provenance = load_settings(type(self).Settings, settings, self.settings_key(),
                                                       arm=arm_name(self.config), config=self.config)
        self.solve_times: list[float] = []
        self._tare = ForceTare()
        self._setup()
        self._reset()  # usable before the first reset()

    @functools.cached_property
    def arm(self) -> ArmModel:
        """This controller's own :class:`~fpctl.model.ArmModel` (its own ``pin.Data``)."""
        return arm_from_config(self.config)

    @functools.cached_property
    def tau_max(self) -> np.ndarray:
        return self.arm.effort_limit.copy()

    @functools.cached_property
    def layout(self) -> Layout:
        """Where each quantity sits in the observation of this arm (``2 n + 5`` numbers, task §4)."""
        return Layout(self.arm.nq)

    def reset(self) -> None:
        """Start a new episode: clear integrators and memories."""
        self.solve_times = []
        self._tare.reset()
        self._reset()

    def _setup(self) -> None:
        """Build what the subclass keeps across episodes, once, before the first :meth:`_reset` (nothing by
        default): a solver, a loaded policy."""

    def _reset(self) -> None:
        """Clear the subclass's state (nothing by default)."""

    def tell_plant(self, plant: Config) -> None:
        """Be told the simulated plant of the next episode (its config), before its reset: what a real arm
        never tells a controller, so only an ``oracle`` is (:func:`fpctl.compare.evaluate`); ignored here."""

    def report(self) -> dict[str, Any]:
        """What the controller counted over its episodes, for the comparison's summary.

        Entries named ``count_*`` (added up over episodes run apart) and ``most_*``
        (maxima) are printed by ``fpctl compare``; the base class counts nothing.
        """
        return {}

    # -- what the experiments ask of a controller class (fpctl tune, fpctl sweep) --------------------------

    @classmethod
    def settings_key(cls) -> str:
        """The name its shipped settings are filed under: :attr:`settings_name`, else :attr:`name`."""
        return cls.settings_name or cls.name

    @classmethod
    def search_space(cls) -> dict[str, tuple[float, float]]:
        """The settings ``fpctl tune`` searches (differential evolution on training starts), with their bounds;
        empty (the default): the controller is not tuned by a search."""
        return {}

    @classmethod
    def designed(cls, config: Config) -> tuple[dict[str, float], str]:
        """Settings ``fpctl tune`` designs from the nominal model of ``config``'s arm before the search, and
        how (for the provenance); none by default."""
        return {}, ""

    @classmethod
    def settings_for_weight(cls, settings: Any, w_p: float) -> Any:
        """These ``settings`` made for the reward's position weight ``w_p`` (its force weight ``1 - w_p``; the
        task's is 0.5): a point of ``fpctl sweep --controller NAME``'s Pareto front. ``None`` (the default):
        the controller has no weighted front."""
        return None

    @classmethod
    def data_files(cls, settings: Any, arm: str = "") -> list[Path]:
        """The files beyond its settings that a controller with ``settings`` loads for the arm ``arm``
        (:func:`fpctl.model.arm_name`; empty: the paper's), such as a policy's weights.

        Experiments that keep results (``fpctl robustness``, ``fpctl sweep``) hash them
        (:func:`fpctl.controllers.fingerprint`), so that a changed file is evaluated
        again; the base class loads none.
        """
        return []

    def act(self, obs: Any) -> np.ndarray:
        """The action for observation ``obs`` (``2 n + 5`` numbers: 9 for two joints), in ``[-1, 1]^n``."""
        o = np.asarray(obs, dtype=np.float64)
        size = self.layout.size
        if o.shape != (size,):
            raise ControllerError(f"{self.name}: observation must have {size} numbers (an arm of {self.arm.nq} "
                                  f"joints), got shape {o.shape}")
        if not np.all(np.isfinite(o)):
            raise ControllerError(f"{self.name}: observation is not finite: {o}")
        t0 = time.perf_counter()
        out = np.asarray(self._act(o), dtype=np.float64)
        self.solve_times.append(time.perf_counter() - t0)
        if out.shape != (self.arm.nq,) or not np.all(np.isfinite(out)):
            raise ControllerError(f"{self.name}: control law returned {out!r}, expected {self.arm.nq} finite numbers")
        a = out / self.tau_max if self.returns_torque else out
        return np.clip(a, -1.0, 1.0)

    def _act(self, obs: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def state(self, obs: np.ndarray) -> State:
        """The state behind an observation: joint state, wall force, errors (task §4)."""
        c, lay = self.config, self.layout
        f_x, f_y = float(obs[lay.fx]) * c.wall.f_max, float(obs[lay.fy]) * c.wall.f_max
        if self.tares_force:
            f_x, f_y = self._tare.update(f_x, f_y, float(obs[lay.d_wall]))
        return State(
            q=obs[lay.q].copy(),
            v=obs[lay.v] * c.task.velocity_scale,
            F_x=f_x,
            F_y=f_y,
            y_err=float(obs[lay.y_err]),
            d_wall=float(obs[lay.d_wall]),
            contact=bool(obs[lay.contact] > 0.5),
        )

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.settings})"


class WallEstimate:
    """Where the wall is, from what the arm observes (a controller is told only the nominal wall).

    The observation carries the distance to the wall (task §4, up to 1 m): before
    contact the wall is at ``x_ee + d``. Touching or pressing, the distance reads
    0, so the estimate stays where the last positive distance put it, the surface
    the end effector reached. Farther than 1 m, or before any observation, it is
    the nominal wall.

    Parameters
    ----------
    x_nominal : float
        The wall the controller was told of (m).
    """

    def __init__(self, x_nominal: float) -> None:
        self.x_nominal = float(x_nominal)
        self.x = self.x_nominal

    def reset(self) -> None:
        self.x = self.x_nominal

    def update(self, x_ee: float, d_observed: float) -> float:
        """The estimate after observing the end effector at ``x_ee`` and the distance ``d_observed`` (m)."""
        if 0.0 < d_observed < 1.0:
            self.x = x_ee + d_observed
        return self.x


class ForceTare:
    """The force sensor's offset, read where the true force is zero: away from the wall.

    While the observed distance to the wall exceeds ``clearance`` the end effector
    touches nothing, so what the force sensor reads is its offset (and noise); the
    running mean of those readings is subtracted from every reading, as one zeroes
    a force-torque sensor before contact. Before the first free reading the offset
    is zero. With an exact sensor the readings are zero and so is the offset.

    Parameters
    ----------
    clearance : float
        Observed distance to the wall (m) beyond which a reading counts as free.
    """

    def __init__(self, clearance: float = 0.005) -> None:
        self.clearance = float(clearance)
        self.reset()

    def reset(self) -> None:
        self._sum = np.zeros(2)
        self._n = 0

    @property
    def offset(self) -> np.ndarray:
        """The estimated offset of ``(F_x, F_y)`` (N)."""
        return self._sum / self._n if self._n else np.zeros(2)

    def update(self, f_x: float, f_y: float, d_observed: float) -> tuple[float, float]:
        """The reading ``(f_x, f_y)`` less the offset, after counting it when ``d_observed > clearance``."""
        if d_observed > self.clearance:
            self._sum += (f_x, f_y)
            self._n += 1
        off = self.offset
        return f_x - float(off[0]), f_y - float(off[1])

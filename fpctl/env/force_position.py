"""The force–position task as a Gymnasium environment (task §1–6)."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from fpctl.config import Config, ConfigError, plant_fields
from fpctl.contact import ContactLaw
from fpctl.env.plant import Actuator, Sensor
from fpctl.errors import FpctlError
from fpctl.model import ArmModel, arm_from_config
from fpctl.observation import Layout
from fpctl.physics import make_stepper
from fpctl.scenario import Scenario, generator, load_scenario

__all__ = ["ForcePositionEnv", "ResetOptionError", "RewardTerms", "SimulationDiverged", "plant_scenario", "reward",
           "task_arm", "task_config"]

_OPTION_KEYS = ("q", "v", "target_y", "ee", "w_p")
#: The largest magnitude each reset option may have (its unit): the config's own bound for the target height and
#: the start position, a few turns for the angles, ten times the observation's velocity scale for the speeds.
_OPTION_BOUNDS = {"q": 100.0, "v": 100.0, "target_y": 10.0, "ee": 10.0}


def task_config(config: Config | dict[str, Any] | str | os.PathLike[str] | None) -> Config:
    """The task of the environment's ``config`` argument, in any form ``gymnasium.make`` can pass.

    Parameters
    ----------
    config : Config, dict, str, path or None
        A :class:`~fpctl.config.Config` (as it is); a nested dict ``{section: {field: value}}`` of
        overrides of the task's defaults (:meth:`Config.from_dict <fpctl.config.Config.from_dict>`, the
        checks of ``--set``); a str or path: a TOML file of sections, read as ``--config`` reads it
        (:meth:`Config.from_toml <fpctl.config.Config.from_toml>`); None: the task's defaults.

    Raises
    ------
    ConfigError
        One line naming the field (or the file) and what is wrong, or the type given.

    Examples
    --------
    >>> task_config({"wall": {"stiffness": 5000}}).wall.stiffness
    5000.0
    >>> task_config({"wall": {"stiffness": -1}})
    Traceback (most recent call last):
    ...
    fpctl.config.ConfigError: wall.stiffness: must be > 0 (N/m), got -1
    """
    if config is None:
        return Config()
    if isinstance(config, Config):
        return config
    if isinstance(config, dict):
        return Config.from_dict(config)
    if isinstance(config, (str, os.PathLike)):
        return Config.from_toml(config)
    raise ConfigError("config must be an fpctl.config.Config, a dict of sections or the path of a TOML file, "
                      f"got {type(config).__name__}")


def plant_scenario(scenario: Scenario | str | os.PathLike[str] | None) -> Scenario | None:
    """The scenario of the environment's ``scenario`` argument: as it is, by name or by file, or None.

    A str or path is what ``--scenario`` takes (:func:`fpctl.scenario.load_scenario`): a shipped
    scenario's name (``fpctl scenarios`` lists them) or the path of a scenario TOML file.

    Raises
    ------
    ConfigError
        An unknown name (listing the shipped ones), a bad file, or another type.

    Examples
    --------
    >>> plant_scenario("payload").name
    'payload'
    """
    if scenario is None or isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, (str, os.PathLike)):
        return load_scenario(os.fspath(scenario))
    raise ConfigError("scenario must be an fpctl.scenario.Scenario, a shipped scenario's name or the path of a "
                      f"scenario TOML file, got {type(scenario).__name__}")


def task_arm(config: Config, curriculum: bool = False) -> ArmModel:
    """The task's arm (:func:`~fpctl.model.arm_from_config`), checked against the task before any episode.

    The arm must reach every point the task can ask of it: the wall's contact point at the target height
    (``(wall.x, task.target_y)``, or the segment along ``task.target_y_range`` with ``task.randomize_target``),
    the start region (``init.x_range`` by ``init.y_range``) and, with ``curriculum``, the near-wall start
    region. Each such rectangle's farthest point from the shoulder must lie within the arm's reach and its
    nearest must not lie nearer than the arm can fold (:attr:`ArmModel.reach <fpctl.model.ArmModel.reach>`).
    The environment loads its arm here, and ``fpctl compare`` calls it before drawing its progress bar.

    Raises
    ------
    ConfigError
        One line naming the fields, the point, its distance from the shoulder and the arm's reach; an
        ``init.posture`` that is not one angle per joint within the joint's limits; or what
        :func:`~fpctl.model.arm_from_config` refuses (an effort limit that is not positive).
    ModelError
        A URDF or robot that cannot be used.

    Examples
    --------
    >>> task_arm(Config().with_overrides(["wall.x=1.0"]))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    fpctl.config.ConfigError: wall.x, task.target_y: ... 1.033 m from the shoulder, beyond the arm's reach of 0.9 m
    """
    arm = arm_from_config(config)
    t, init, w = config.task, config.init, config.wall
    regions = [("wall.x, task.target_y_range" if t.randomize_target else "wall.x, task.target_y",
                "the wall's contact point", (w.x, w.x), t.target_y_range if t.randomize_target else (t.target_y,) * 2),
               ("init.x_range, init.y_range", "the start position", init.x_range, init.y_range)]
    if curriculum:
        d = init.near_wall_d_range
        regions.append(("wall.x, init.near_wall_d_range, init.near_wall_y_range", "the near-wall start position",
                        (w.x - d[1], w.x - d[0]), init.near_wall_y_range))
    if init.posture:
        _check_posture(arm, init.posture)
    shoulder, near, far = arm.reach
    for fields, what, xs, ys in regions:
        corners = np.array([(x, y) for x in xs for y in ys], dtype=float)
        farthest = corners[np.argmax(np.linalg.norm(corners - shoulder, axis=1))]
        nearest = np.clip(shoulder, corners.min(axis=0), corners.max(axis=0))  # the rectangle's point nearest it
        d_far, d_near = (float(np.linalg.norm(p - shoulder)) for p in (farthest, nearest))
        if d_far > far:
            p, dist, limit = farthest, d_far, f"beyond the arm's reach of {far:.4g} m"
        elif d_near < near:
            p, dist, limit = nearest, d_near, f"nearer than the arm can fold ({near:.4g} m)"
        else:
            continue
        raise ConfigError(f"{fields}: {what} ({p[0]:.4g}, {p[1]:.4g}) m cannot be reached: {dist:.4g} m from the "
                          f"shoulder, {limit}")
    return arm


def _check_posture(arm: ArmModel, posture: tuple[float, ...]) -> None:
    """``init.posture``: one angle per joint of ``arm``, each within its limits, or a ``ConfigError``."""
    if len(posture) != arm.nq:
        raise ConfigError(f"init.posture: expected {arm.nq} angles, one per joint of the arm, got {len(posture)} (rad)")
    lower, upper = arm.position_limits
    for name, angle, lo, hi in zip(list(arm.model.names)[1:], posture, lower, upper):
        if not lo <= angle <= hi:
            raise ConfigError(f"init.posture: {name} = {angle:g} rad is outside its limits [{lo:.4g}, {hi:.4g}] rad")


class ResetOptionError(FpctlError, ValueError):
    """A ``reset(options=...)`` entry is unknown or invalid."""


class SimulationDiverged(FpctlError, FloatingPointError):
    """The simulated state left physical bounds (a joint speed above :data:`MAX_JOINT_SPEED`, or not finite).

    With the default 1 ms physics sub-step it does not happen; a long sub-step
    (``task.dt / task.substeps``) makes the semi-implicit Euler integration unstable.
    """


#: rad/s; a joint faster than this (or a state that is not finite) stops the episode: the integration diverged.
MAX_JOINT_SPEED = 1e4


@dataclass(frozen=True, slots=True)
class _StepConstants:
    """The numbers one control step needs, unpacked from the config once (and again when ``w_p`` changes)."""

    x_wall: float  # m
    f_max: float  # N, the observation's force scale
    f_star: float  # N, the target force F_x*
    f_contact: float  # N, |F_x| above this is contact
    inv_velocity_scale: float  # s/rad
    k_distance: float  # free space: coefficient of -d²
    k_progress: float  # free space: coefficient of the progress
    k_force: float  # contact: w_F times the coefficient of -(F_x - F_x*)²
    contact_bonus: float
    k_height: float  # w_p times the coefficient of -y_err²
    safety_penalty: float
    f_safe: float  # N, |F_x| above this is penalised
    k_smooth: float  # coefficient of -‖a‖²
    height: float  # the coefficient of -y_err², before w_p: for dR/dw_p
    force: float  # the coefficient of -(F_x - F_x*)², before w_F = 1 - w_p: for dR/dw_p


class RewardTerms(NamedTuple):
    """One step's reward terms (task §5), and the reward's derivative with respect to the position weight."""

    r_x: float  # contact: force tracking and the bonus; free space: distance and progress
    r_y: float  # height tracking
    r_safe: float  # the safety penalty
    r_smooth: float  # the action's size
    dR_dw_p: float  # the reward is affine in w_p (w_F = 1 - w_p): R(w') = R(w_p) + (w' - w_p) dR/dw_p


_new_terms = tuple.__new__


def reward(c: _StepConstants, fx: float, d: float, d_prev: float, y_err: float,
           action: list[float]) -> tuple[float, RewardTerms]:
    """The reward of one step (task §5) and its terms, from the state reached.

    ``fx`` the wall force (N), ``d`` and ``d_prev`` the distance to the wall now and
    one step before (m, 0 in contact), ``y_err`` the target height less the height
    (m), ``action`` the normalised torque (clipped, one number per joint).
    """
    dr_dw = -c.height * y_err * y_err
    if abs(fx) > c.f_contact:
        e = fx - c.f_star
        r_x = -c.k_force * e * e + c.contact_bonus
        dr_dw += c.force * e * e
    else:
        r_x = -c.k_distance * d * d + c.k_progress * (d_prev - d)
    r_y = -c.k_height * y_err * y_err
    r_safe = -c.safety_penalty if abs(fx) > c.f_safe else 0.0
    a2 = 0.0
    for x in action:
        a2 += x * x
    r_smooth = -c.k_smooth * a2
    # tuple.__new__ builds the named tuple without its Python-level constructor, 0.4 of the 1.2 us per step
    # this function costs (AMD EPYC; the step is about 16 us)
    return r_x + r_y + r_safe + r_smooth, _new_terms(RewardTerms, (r_x, r_y, r_safe, r_smooth, dr_dw))


class ForcePositionEnv(gym.Env):
    r"""A 2-DOF planar arm that must reach a wall, press it with 15 N and hold a height.

    Reproduces the task of the paper, *Multi-Objective Force-Position Control in Collaborative Robotic
    Systems via Model-Free Deep Policy Networks*, exactly as the task specification (the docs' *The task*
    page) defines it. Every number below is a default of a :class:`fpctl.config.Config` field.

    **Description.** The arm (``urdf/planar_2dof.urdf``: ``l = (0.5, 0.4)`` m,
    ``m = (2.0, 1.5)`` kg, joint damping 0.5 N m s/rad) moves in a vertical plane
    under gravity. A rigid wall stands at ``x = 0.72`` m. The end effector must
    reach it, press with ``F_x* = -15`` N (the wall's force on it) and bring its
    height to ``y* = 0.26`` m.

    **Action space.** ``Box(-1, 1, (2,), float32)``: the joint torques divided by
    the URDF's effort limits ``(40, 20)`` N m, clipped to ``[-1, 1]``, held for
    the control period of 0.01 s.

    **Observation space.** ``Box((9,), float64)``:

    ===  ==============================  =======================  ========
    idx  observation                     unit                     range
    ===  ==============================  =======================  ========
    0    ``q1``                          rad                      R
    1    ``q2``                          rad                      R
    2    ``q̇1 / 10``                     rad/s / (10 rad/s)       R
    3    ``q̇2 / 10``                     rad/s / (10 rad/s)       R
    4    ``F_x / F_max``                 N / 60 N                 [-1, 1]
    5    ``F_y / F_max``                 N / 60 N                 [-1, 1]
    6    ``clip(y* - y_ee, -1, 1)``      m                        [-1, 1]
    7    ``clip(x_wall - x_ee, 0, 1)``   m                        [0, 1]
    8    contact (``|F_x| > 0.5`` N)     {0, 1}                   [0, 1]
    ===  ==============================  =======================  ========

    **Other arms.** An arm of ``n`` joints with parallel axes along ``x``, ``y`` or ``z`` (``arm.urdf``, e.g.
    ``urdf/planar_3dof.urdf``) has ``n`` actions and ``2 n + 5`` observations: its
    ``n`` angles, its ``n`` scaled speeds, then the five numbers above, in the same
    order (:class:`fpctl.observation.Layout`).

    **Rewards** (once per control step, at the state reached):
    free space ``r_x = -30 d² + 80 Δx`` with ``d = max(x_wall - x_ee, 0)`` and
    ``Δx`` the progress towards the wall this step; in contact
    ``r_x = w_F (-0.05 (F_x - F_x*)²) + 8``; always ``r_y = w_p (-15 y_err²)``,
    ``r_safe = -10`` when ``|F_x| > 0.92 F_max``, ``r_smooth = -0.005 ‖a‖²``;
    ``R = r_x + r_y + r_safe + r_smooth``, ``w_p = 0.5``, ``w_F = 1 - w_p``.

    **Starting state.** ``q̇ = 0`` and the end effector uniform in
    ``x ∈ [0.35, 0.50]``, ``y ∈ [0.55, 0.70]`` m, elbow up (``q2 < 0``): of the
    postures within the URDF's joint limits that put it there, the one nearest the
    reference posture (``init.posture``; by default the elbow's,
    :meth:`ArmModel.ik <fpctl.model.ArmModel.ik>`), its angles in ``(-π, π]`` where
    the limits allow; a start that no posture within them reaches is a
    :class:`ResetOptionError` naming the point. With
    ``curriculum=True`` (training only), with probability 0.4 a start near the
    wall: ``x_wall - x ∈ [0.005, 0.03]``, ``y ∈ [0.20, 0.50]``. The random
    numbers are drawn in this order: the curriculum coin (only when the
    curriculum is on), the target height (only with ``task.randomize_target``),
    then ``x``, then ``y``.

    **Episode end.** Truncated after ``task.duration`` (5 s: 500 steps), by the
    environment itself, whether made directly or by ``gymnasium.make`` (the
    registration sets no ``max_episode_steps``, so a changed duration holds); never
    terminated.

    **Physics.** 10 semi-implicit Euler sub-steps of 1 ms per control step,
    the wall force recomputed every sub-step (:mod:`fpctl.physics`).

    Parameters
    ----------
    config : Config, dict, str or path, optional
        The task (:func:`~fpctl.env.task_config`): a :class:`~fpctl.config.Config`, a
        nested dict of overrides of the defaults (``{"wall": {"stiffness": 5000}}``, checked as ``--set``
        is), or the path of a TOML file (as ``--config`` reads it). Default: the task's defaults.
    curriculum : bool, default False
        Use the near-wall curriculum at resets (training). Evaluation leaves it off.
    render_mode : {None, "rgb_array"}
        ``"rgb_array"`` draws the arm, the wall, the target and the force.
    backend : {"auto", "compiled", "pinocchio"}
        The physics backend (:func:`fpctl.physics.make_stepper`).
    scenario : Scenario, str or path, optional
        How the simulated plant differs from ``config`` (:mod:`fpctl.scenario`;
        :func:`~fpctl.env.plant_scenario`: a :class:`~fpctl.scenario.Scenario`, a shipped
        scenario's name or a scenario TOML file, as ``--scenario`` takes them):
        its fields are drawn at every reset from a generator seeded by the reset's
        seed. ``config`` stays the nominal task (what controllers are told; the
        observation's force scale and the safety limit are its); the episode's
        plant, :attr:`plant`, moves the wall, changes the arm, the contact law,
        the sensors (``sensor.*``: noise and bias on the observation only; the
        reward and ``info`` keep the true state) and the actuators
        (``actuator.*``: delay and noise of the applied torque).

    Notes
    -----
    ``reset(options=...)`` replays any scenario: ``q`` (rad) and ``v`` (rad/s)
    give the start explicitly (``v`` defaults to zero), or ``ee`` gives a start
    position ``(x, y)`` (m) solved as the drawn starts are; ``target_y`` (m)
    sets the target height (``|q|``, ``|v|`` at most 100, ``|target_y|``,
    ``|x|``, ``|y|`` at most 10, as the config's fields); ``w_p`` (in ``[0, 1]``) sets the reward's position
    weight for this episode (``w_F = 1 - w_p``; without it, the config's).
    ``info`` holds every reward term (``r_x``, ``r_y``,
    ``r_safe``, ``r_smooth``) and the reward's derivative with respect to the
    position weight, ``dR_dw_p`` (the reward is affine in ``w_p``, so the step's
    reward under any other weight ``w`` is ``R + (w - w_p) dR_dw_p``), the
    contact force ``F_x``, ``F_y`` (N), the end
    effector's ``x``, ``y`` (m), the applied torque ``tau`` (N m; with
    ``actuator.speed_limit``, what the drives are given), ``target_y``
    and ``phase`` (``"free"`` or ``"contact"``, from the true force). With a
    scenario, ``info["plant"]`` holds the values drawn for this episode.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(
        self,
        config: Config | dict[str, Any] | str | os.PathLike[str] | None = None,
        *,
        curriculum: bool = False,
        render_mode: str | None = None,
        backend: str = "auto",
        scenario: Scenario | str | os.PathLike[str] | None = None,
    ) -> None:
        config = task_config(config)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        scenario = plant_scenario(scenario)
        self.config = config
        self.curriculum = bool(curriculum)
        self.render_mode = render_mode
        self.backend = backend
        self.scenario = scenario
        self.plant = config  # this episode's plant: config with the scenario's draws
        self.drawn: dict[str, Any] = {}
        self._scenario_rng = generator(None)
        self.arm = task_arm(config, self.curriculum)
        n = self._n = self.arm.nq
        self.layout = Layout(n)  # where each quantity sits in the observation (task §4)
        self.law = ContactLaw(config.wall)
        t = config.task
        # The stepper gets an arm (and pin.Data) of its own: ik, render and users of env.arm never touch it.
        self._stepper = make_stepper(backend, arm_from_config(config), self.law, t.dt, t.substeps)
        self.tau_max = self.arm.effort_limit.copy()  # positive: arm_from_config checked them
        self.action_space = spaces.Box(-1.0, 1.0, shape=(n,), dtype=np.float32)
        low, high = self.layout.bounds()
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        self._obs = np.zeros(self.layout.size)
        self._tau = np.zeros(n)
        self._target_y = t.target_y
        self._d_prev = 0.0
        self._t = 0
        self._n_steps = t.n_steps
        self._arms: dict[Any, ArmModel] = {}
        self._use_plant(config, built=True)
        self._set_weight(config.reward.w_p)

    def _use_plant(self, plant: Config, built: bool = False) -> None:
        """Simulate ``plant`` from now on (its arm, wall, sensors and actuators); ``built``: the stepper has it."""
        self.plant = plant
        if not built:
            key = tuple(getattr(plant.arm, name) for name in plant_fields()["arm"])
            if key not in self._arms:
                self._arms[key] = arm_from_config(plant)
            self.law = ContactLaw(plant.wall)
            self._stepper.set_plant(self._arms[key], self.law)
        a = plant.actuator
        self.sensor = Sensor(plant.sensor, self.arm, self.layout)
        self.actuator = Actuator(a, self.tau_max)
        # The stepper keeps each drive's compiled step: switching costs a look-up.
        self._stepper.set_drives(self.arm.speed_limits("actuator.speed_limit") if a.speed_limit else None,
                                 self.tau_max)

    def _set_weight(self, w_p: float) -> None:
        """Unpack the step's constants once, with the position weight ``w_p``."""
        config, t, r = self.config, self.config.task, self.config.reward
        self.w_p = float(w_p)
        self._c = _StepConstants(
            x_wall=self.plant.wall.x, f_max=config.wall.f_max, f_star=t.target_force, f_contact=t.contact_threshold,
            inv_velocity_scale=1.0 / t.velocity_scale, k_distance=r.distance, k_progress=r.progress,
            k_force=(1.0 - self.w_p) * r.force, contact_bonus=r.contact_bonus, k_height=self.w_p * r.height,
            safety_penalty=r.safety_penalty, f_safe=r.safety_fraction * config.wall.f_max, k_smooth=r.smooth,
            height=r.height, force=r.force,
        )

    # -- Gymnasium API -----------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        options = options or {}
        if self.scenario is not None:
            if seed is not None:
                self._scenario_rng = generator(seed)
            plant, self.drawn = self.scenario.draw(self.config, self._scenario_rng)
            self._use_plant(plant)
            self._set_weight(self.w_p)
        q, v, target = self._start(options)
        w_p = self.config.reward.w_p
        if "w_p" in options:
            w_p = _finite_scalar(options["w_p"], "w_p", "")
            if not 0.0 <= w_p <= 1.0:
                raise ResetOptionError(f"w_p: the position weight must be in [0, 1], got {w_p:g}")
        if w_p != self.w_p:
            self._set_weight(w_p)
        self._target_y = target
        self._stepper.set_state(q, v)
        self._t = 0
        self._d_prev = max(self.plant.wall.x - float(self._stepper.p[0]), 0.0)
        self._tau[:] = 0.0
        self.actuator.reset(self.np_random)
        self.sensor.reset(self.np_random)
        self._write_obs()
        return self._obs.copy(), self._info(0.0, 0.0, 0.0, 0.0, 0.0)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        try:
            a = np.asarray(action, dtype=np.float64).reshape(self._n)
        except ValueError:
            raise ValueError(f"action must have {self._n} numbers (one per joint), got {action!r}") from None
        al = a.tolist()
        if not math.isfinite(sum(al)) and not all(map(math.isfinite, al)):  # before the clip, which hides inf
            raise ValueError(f"action must be finite, got {action!r}")
        a = np.clip(a, -1.0, 1.0)
        np.multiply(a, self.tau_max, out=self._tau)
        if self.actuator.active:
            self.actuator.apply(self._tau, self.np_random)
        st = self._stepper
        st.step(self._tau)
        self._t += 1
        for x in st.v.tolist():
            if not abs(x) < MAX_JOINT_SPEED:  # also catches NaN
                self._diverged()
        d = max(self._c.x_wall - float(st.p[0]), 0.0)
        value, terms = reward(self._c, float(st.force[0]), d, self._d_prev, self._target_y - float(st.p[1]),
                              a.tolist())
        self._d_prev = d
        self._write_obs()
        truncated = self._t >= self._n_steps
        return self._obs.copy(), value, False, truncated, self._info(*terms)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        from fpctl.env.render import render_arm

        return render_arm(self.arm.points(np.array(self._stepper.q)), float(self._stepper.force[0]),
                          self.plant.wall.x, self._target_y)

    # -- internals -------------------------------------------------------------

    def _diverged(self) -> None:
        st, sub = self._stepper, self.config.task.dt / self.config.task.substeps
        q, v = (", ".join(f"{x:.3g}" for x in a.tolist()) for a in (st.q, st.v))
        raise SimulationDiverged(
            f"task.dt / task.substeps: the simulation diverged at step {self._t} (q = [{q}] rad, q_dot = [{v}] "
            f"rad/s); the physics sub-step is {sub * 1e3:g} ms, make it shorter (the default is 1 ms: "
            f"task.dt = 0.01, task.substeps = 10)")

    def _write_obs(self) -> None:
        st, o, c, n, lay = self._stepper, self._obs, self._c, self._n, self.layout
        inv_vs = c.inv_velocity_scale
        for i, (qi, vi) in enumerate(zip(st.q.tolist(), st.v.tolist())):  # per element: faster than slices here
            o[i], o[n + i] = qi, vi * inv_vs
        fx, fy = float(st.force[0]), float(st.force[1])
        o[lay.fx], o[lay.fy] = fx / c.f_max, fy / c.f_max
        ey = self._target_y - float(st.p[1])
        o[lay.y_err] = -1.0 if ey < -1.0 else (min(ey, 1.0))
        dw = c.x_wall - float(st.p[0])
        o[lay.d_wall] = 0.0 if dw < 0.0 else (min(dw, 1.0))
        o[lay.contact] = 1.0 if abs(fx) > c.f_contact else 0.0
        if self.sensor.active:
            self.sensor.apply(o, c, self._target_y, self.np_random)

    def _info(self, r_x: float, r_y: float, r_safe: float, r_smooth: float, dr_dw: float) -> dict[str, Any]:
        st = self._stepper
        return {
            "r_x": r_x,
            "r_y": r_y,
            "r_safe": r_safe,
            "r_smooth": r_smooth,
            "dR_dw_p": dr_dw,
            "F_x": float(st.force[0]),
            "F_y": float(st.force[1]),
            "x": float(st.p[0]),
            "y": float(st.p[1]),
            "tau": self._tau.copy(),
            "target_y": self._target_y,
            "w_p": self.w_p,
            "phase": "contact" if abs(float(st.force[0])) > self._c.f_contact else "free",
            "t": self._t * self.config.task.dt,
        } | ({"plant": dict(self.drawn)} if self.scenario is not None else {})

    def _start(self, options: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, float]:
        """The start state and target: from ``options`` where given, else drawn."""
        if not isinstance(options, dict):
            raise ResetOptionError(f"options must be a dict, got {type(options).__name__}")
        unknown = set(options) - set(_OPTION_KEYS)
        if unknown:
            raise ResetOptionError(f"unknown reset option(s) {sorted(unknown)}; known: {', '.join(_OPTION_KEYS)}")
        if "q" in options and "ee" in options:
            raise ResetOptionError("give either q or ee in reset options, not both")
        rng = self.np_random
        t, init = self.config.task, self.config.init
        near = self.curriculum and rng.random() < init.curriculum_prob
        target = t.target_y
        if t.randomize_target:
            target = float(rng.uniform(*t.target_y_range))
        if "target_y" in options:
            target = _finite_scalar(options["target_y"], "target_y", "m")
        if "q" in options:
            q = _finite_vector(options["q"], "q", "rad", self._n)
        else:
            if "ee" in options:
                x, y = _finite_vector(options["ee"], "ee", "m")
            elif near:
                x = self.plant.wall.x - float(rng.uniform(*init.near_wall_d_range))
                y = float(rng.uniform(*init.near_wall_y_range))
            else:
                x = float(rng.uniform(*init.x_range))
                y = float(rng.uniform(*init.y_range))
            try:
                q = self.arm.ik(x, y, init.elbow, init.posture or None)
            except ValueError as exc:
                source = ("ee" if "ee" in options else "init.near_wall_d_range, init.near_wall_y_range" if near
                          else "init.x_range, init.y_range")
                raise ResetOptionError(f"{source}: the start position ({x:g}, {y:g}) m cannot be reached: {exc}"
                                       ) from None
        v = _finite_vector(options["v"], "v", "rad/s", self._n) if "v" in options else np.zeros(self._n)
        return q, v, target

    # -- pickling: rebuild the model and the compiled stepper ------------------

    def rng_state(self) -> dict[str, Any]:
        """The states of the random generators that resets and sensors draw from (plain, JSON-able data).

        With :meth:`set_rng_state`, a training run's checkpoint continues the same
        streams; see :mod:`fpctl.learn.checkpoint`.
        """
        return {"np_random": self.np_random.bit_generator.state, "scenario": self._scenario_rng.bit_generator.state}

    def set_rng_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`rng_state` returned (a malformed state raises ``ValueError``/``TypeError``)."""
        for gen, key in ((self.np_random, "np_random"), (self._scenario_rng, "scenario")):
            gen.bit_generator.state = state[key]

    def __getstate__(self) -> dict[str, Any]:
        st = self._stepper
        return {
            "config": self.config,
            "curriculum": self.curriculum,
            "render_mode": self.render_mode,
            "backend": self.backend,
            "scenario": self.scenario,
            "plant": self.plant,
            "drawn": self.drawn,
            "scenario_rng": self._scenario_rng,
            "delay": self.actuator.state(),
            "obs": self._obs.copy(),
            "q": np.array(st.q),
            "v": np.array(st.v),
            "target_y": self._target_y,
            "w_p": self.w_p,
            "d_prev": self._d_prev,
            "t": self._t,
            "tau": self._tau.copy(),
            "np_random": self._np_random,
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["config"], curriculum=state["curriculum"], render_mode=state["render_mode"],
                      backend=state["backend"], scenario=state.get("scenario"))
        if "plant" in state and state["plant"] is not state["config"]:
            self._use_plant(state["plant"])
        self.drawn = state.get("drawn", {})
        self._scenario_rng = state.get("scenario_rng", self._scenario_rng)
        self.actuator.restore(state.get("delay"))
        self._stepper.set_state(state["q"], state["v"])
        self._target_y, self._d_prev, self._t = state["target_y"], state["d_prev"], state["t"]
        self._set_weight(state.get("w_p", self.w_p))
        self._tau[:] = state["tau"]
        self._np_random = state["np_random"]
        if "obs" in state:  # as observed: noisy sensors would draw anew
            self._obs[:] = state["obs"]
        else:
            self._write_obs()


def _finite_vector(value: Any, name: str, unit: str, n: int = 2) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ResetOptionError(f"{name} must be {n} numbers ({unit}), got {value!r}") from None
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ResetOptionError(f"{name} must be {n} finite numbers ({unit}), got {value!r}")
    bound = _OPTION_BOUNDS[name]
    if np.any(np.abs(a) > bound):
        raise ResetOptionError(f"{name} must be {n} numbers in [-{bound:g}, {bound:g}] ({unit}), got {value!r}")
    return a


def _finite_scalar(value: Any, name: str, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ResetOptionError(f"{name} must be a number ({unit}), got {value!r}")
    if not math.isfinite(float(value)):
        raise ResetOptionError(f"{name} must be finite ({unit}), got {value!r}")
    bound = _OPTION_BOUNDS.get(name)
    if bound is not None and abs(float(value)) > bound:
        raise ResetOptionError(f"{name} must be in [-{bound:g}, {bound:g}] ({unit}), got {value!r}")
    return float(value)

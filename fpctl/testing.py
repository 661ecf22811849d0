"""Random planar arms for tests and benchmarks: fpctl on arms nobody tuned it for (issue 29, item 5).

:func:`random_planar_arm` draws an arm of 2 to 5 revolute links about z from a
seed, in the style of ``urdf/planar_3dof.urdf``: uniform-density links (centre of
mass near mid-length, inertia near a slender rod's), joint viscous damping, and
effort and velocity limits, each drawn in a plausible range (:data:`RANGES`). Its
links are scaled to a total length drawn in ``RANGES["reach"]``, and the draw is
redone until :func:`fpctl.env.task_arm` accepts the arm for the task: the wall's
contact point at the target height and the start region within its reach, and
nearer than it can fold. Effort limits are a drawn multiple of the worst static
torque the task can ask of each joint (the arm stretched horizontally, holding
itself and pressing with the target force at its tip), so that every arm can
hold the task.

The module lives in the package (not in ``tests/``) so that the tests and
``benchmarks/random_arms.py`` import it the same way, and a user can try fpctl
on a random arm.

Examples
--------
>>> arm = random_planar_arm(11)
>>> arm.links, arm.seed
(2, 11)
>>> arm.urdf.startswith('<?xml version="1.0"?>')
True
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fpctl.config import Config, ConfigError
from fpctl.env import task_arm

__all__ = ["RANGES", "RandomArm", "random_planar_arm"]

#: The ranges each drawn number is uniform in (SI units). ``links``: the number of links (inclusive);
#: ``length_weight``: each link's share of the total length before normalising; ``reach``: the total length (m);
#: ``density``: mass per length (kg/m; the paper's arm 4 and 3.75); ``com``: centre of mass along the link, as a
#: fraction of its length; ``inertia``: izz over a uniform rod's m l^2 / 12; ``damping``: joint viscous damping
#: (N m s / rad; the shipped arms 0.5); ``effort_margin``: the effort limit over the worst static torque (the paper's
#: arm 1.4 at the shoulder, 2.2 at the elbow); ``velocity``: the joint velocity limit (rad/s; the shipped arms 30).
RANGES: dict[str, tuple[float, float]] = {
    "links": (2, 5),
    "length_weight": (0.5, 1.5),
    "reach": (0.95, 1.3),
    "density": (2.0, 6.0),
    "com": (0.4, 0.6),
    "inertia": (0.8, 1.5),
    "damping": (0.1, 1.0),
    "effort_margin": (1.5, 3.0),
    "velocity": (5.0, 30.0),
}

#: Draws tried before giving up on a seed (each one a new arm from the same generator).
MAX_DRAWS = 100


@dataclass(frozen=True)
class RandomArm:
    """A drawn arm: its URDF text and what was drawn.

    Attributes
    ----------
    seed : int
        The seed it was drawn from.
    urdf : str
        The URDF, joints ``joint1`` ... about z, the frame ``ee`` at the tip.
    lengths, masses, efforts, velocities, damping : tuple of float
        Per link from the shoulder: length (m), mass (kg), effort limit (N m), velocity limit (rad/s),
        joint viscous damping (N m s / rad).
    """

    seed: int
    urdf: str
    lengths: tuple[float, ...]
    masses: tuple[float, ...]
    efforts: tuple[float, ...]
    velocities: tuple[float, ...]
    damping: tuple[float, ...]

    @property
    def links(self) -> int:
        """The number of links (and of joints)."""
        return len(self.lengths)

    @property
    def name(self) -> str:
        """``random_<seed>``: the URDF's robot name and file name (so no shipped settings match it)."""
        return f"random_{self.seed}"

    def write(self, folder: str | Path) -> Path:
        """Write the URDF to ``folder/<name>.urdf`` and return its path."""
        path = Path(folder) / f"{self.name}.urdf"
        path.write_text(self.urdf)
        return path

    def config(self, folder: str | Path, base: Config | None = None) -> Config:
        """``base`` (default: the task's defaults) on this arm, its URDF written to ``folder``."""
        return (base or Config()).with_overrides([f'arm.urdf="{self.write(folder)}"'])

    def summary(self) -> str:
        """One line: the links' lengths (m), masses (kg) and effort limits (N m)."""
        def f(xs: tuple[float, ...], fmt: str) -> str:
            return "/".join(format(x, fmt) for x in xs)
        return (f"{self.name}: {self.links} links, lengths {f(self.lengths, '.3f')} m, masses {f(self.masses, '.2f')} "
                f"kg, efforts {f(self.efforts, '.1f')} N m")


def random_planar_arm(seed: int, links: int | None = None, config: Config | None = None) -> RandomArm:
    """A random planar arm that can do the task ``config`` (default: the task's defaults).

    Parameters
    ----------
    seed : int
        Seed of :func:`numpy.random.default_rng`; the same seed gives the same arm.
    links : int, optional
        The number of links; default drawn in ``RANGES["links"]``.
    config : Config, optional
        The task the arm is checked against (its wall, target height, start region, target force, gravity).

    Raises
    ------
    ConfigError
        No draw of :data:`MAX_DRAWS` could do the task (a task out of ``RANGES["reach"]``).
    """
    import tempfile

    cfg = config or Config()
    rng = np.random.default_rng(seed)
    n = int(links) if links is not None else int(rng.integers(RANGES["links"][0], RANGES["links"][1] + 1))
    reason = ""
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(MAX_DRAWS):
            arm = _draw(seed, n, rng, cfg)
            try:
                task_arm(arm.config(tmp, cfg))
            except ConfigError as e:
                reason = str(e)
                continue
            return arm
    raise ConfigError(f"no random {n}-link arm of seed {seed} in {MAX_DRAWS} draws can do the task: {reason}")


def _draw(seed: int, n: int, rng: np.random.Generator, cfg: Config) -> RandomArm:
    """One draw of an ``n``-link arm from ``rng`` (see :data:`RANGES`)."""
    def u(key: str, size: int | None = None) -> np.ndarray:
        return rng.uniform(*RANGES[key], size)

    weights = u("length_weight", n)
    lengths = np.round(weights / weights.sum() * u("reach"), 3)
    masses = np.round(u("density", n) * lengths, 3)
    com = u("com", n) * lengths
    izz = u("inertia", n) * masses * lengths**2 / 12
    damping = np.round(u("damping", n), 2)
    velocity = np.round(u("velocity", n), 1)
    # The worst static torque at joint i: the arm stretched horizontally holds its outer links and presses the
    # target force at the tip.
    joint_x = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    com_x = joint_x + com
    g, f = abs(cfg.arm.gravity), abs(cfg.task.target_force)
    static = np.array([g * np.sum(masses[i:] * (com_x[i:] - joint_x[i])) + f * (lengths.sum() - joint_x[i])
                       for i in range(n)])
    efforts = np.round(u("effort_margin", n) * static, 1)
    name = f"random_{seed}"
    parts = ['<?xml version="1.0"?>',
             f"<!-- A random planar arm of {n} links drawn by fpctl.testing.random_planar_arm({seed}). -->",
             f'<robot name="{name}">', '  <link name="base_link"/>']
    parent, offset = "base_link", 0.0
    for i in range(n):
        k = i + 1
        parts += [
            f'  <link name="link{k}">',
            "    <inertial>",
            f'      <origin xyz="{com[i]:.6g} 0 0" rpy="0 0 0"/>',
            f'      <mass value="{masses[i]:.6g}"/>',
            f'      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="{izz[i]:.6g}" iyz="0" izz="{izz[i]:.6g}"/>',
            "    </inertial>",
            "  </link>",
            f'  <joint name="joint{k}" type="revolute">',
            f'    <parent link="{parent}"/>',
            f'    <child link="link{k}"/>',
            f'    <origin xyz="{offset:.6g} 0 0" rpy="0 0 0"/>',
            '    <axis xyz="0 0 1"/>',
            (f'    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="{efforts[i]:.6g}" '
             f'velocity="{velocity[i]:.6g}"/>'),
            f'    <dynamics damping="{damping[i]:.6g}" friction="0.0"/>',
            "  </joint>",
        ]
        parent, offset = f"link{k}", float(lengths[i])
    parts += ['  <link name="ee"/>', '  <joint name="ee_fixed" type="fixed">', f'    <parent link="{parent}"/>',
              '    <child link="ee"/>', f'    <origin xyz="{offset:.6g} 0 0" rpy="0 0 0"/>', "  </joint>",
              "</robot>", ""]
    return RandomArm(seed, "\n".join(parts), *(tuple(float(x) for x in a)
                                                for a in (lengths, masses, efforts, velocity, damping)))

"""The base of every error fpctl raises for input it cannot use.

Each domain has its own class (:class:`~fpctl.config.ConfigError`,
:class:`~fpctl.model.ModelError`, :class:`~fpctl.controllers.ControllerError`,
:class:`~fpctl.env.ResetOptionError`, :class:`~fpctl.learn.policy.PolicyError`,
:class:`~fpctl.sweep.SweepError`, :class:`~fpctl.train.TrainError`), all derived
from :class:`FpctlError`, so that a program (the command line among them) can
catch "the user's input is wrong" in one place and let genuine bugs through:

>>> from fpctl.config import Config, ConfigError
>>> from fpctl.errors import FpctlError
>>> issubclass(ConfigError, FpctlError)
True
>>> try:
...     Config().with_overrides(["wall.stiffness=-1"])
... except FpctlError as exc:
...     print(exc)
wall.stiffness: must be > 0 (N/m), got -1
"""

from __future__ import annotations

__all__ = ["FpctlError"]


class FpctlError(Exception):
    """Input fpctl cannot use: its message names the field or file and what is allowed."""

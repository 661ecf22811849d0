"""A controller from outside fpctl, as a user would write one: the source the plugin tests install.

Gravity compensation and a joint PD towards a point 1 cm behind the wall, at the target height.
"""

from dataclasses import dataclass

from fpctl.config import Settings, param
from fpctl.controllers import Controller


@dataclass(frozen=True)
class PDSettings(Settings):
    _name = "joint_pd"
    gain: float = param(60.0, "N m/rad", "Joint stiffness.", lo=0.0, lo_open=True)


class JointPD(Controller):
    Settings = PDSettings

    def _reset(self):
        self.q_goal = None

    def _act(self, obs):
        s = self.state(obs)
        if self.q_goal is None:
            self.q_goal = self.arm.ik(self.config.wall.x + 0.01, self.arm.fk(s.q)[1] + s.y_err)
        return self.arm.G(s.q) + self.settings.gain * (self.q_goal - s.q) - 6.0 * s.v


class Bare(JointPD):
    Settings = Settings


class NotAController:
    pass

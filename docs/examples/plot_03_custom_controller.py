"""
Writing and registering a controller
====================================

A controller subclasses :class:`fpctl.controllers.Controller`, writes the
control law in ``_act`` (a joint torque in N m, from the 9-number observation)
and registers a name. The base class checks the observation, saturates the
torque to the URDF's effort limits and times every call; registered, the
controller can be compared with the others (``fpctl compare`` in the same
process, or through an entry point of your package).

Ours: gravity compensation plus a joint-space PD towards the inverse-kinematics
solution of a point 1 cm behind the wall, at the target height.
"""


from fpctl.compare import compare
from fpctl.config import Config
from fpctl.controllers import Controller, register


class JointPD(Controller):
    name = "joint_pd"

    def _reset(self):
        self.q_goal = None

    def _act(self, obs):
        s = self.state(obs)  # q, v, F_x, ... rebuilt from the observation (SPEC §4)
        if self.q_goal is None:
            y_star = self.arm.fk(s.q)[1] + s.y_err
            self.q_goal = self.arm.ik(self.config.wall.x + 0.01, y_star)
        return self.arm.G(s.q) + 60.0 * (self.q_goal - s.q) - 6.0 * s.v


register("joint_pd", JointPD, "joint-space PD to a point behind the wall (example)")

results = compare(["joint_pd", "hybrid"], Config(), episodes=5, show_progress=False)
for name, r in results.items():
    a = r.aggregates
    print(f"{name:10s} pos err {a['pos_error'].mean:.4f} m, force err {a['force_error'].mean:.3f} N, "
          f"contact {a['contact_ratio'].mean:.3f}, peak |F| {a['peak_force'].mean:.1f} N")

"""
Writing your own controller, and running it from the command line
==================================================================

A controller subclasses :class:`fpctl.controllers.Controller`, writes the
control law in ``_act`` (a joint torque in N m, from the 9-number observation)
and, if it keeps state, ``_reset`` (cleared at every episode; ``_setup`` builds
what lasts across episodes, once, before the first). The base class checks the observation,
saturates the torque to the URDF's effort limits and times every call.

Ours: gravity compensation plus a joint-space PD towards the inverse-kinematics
solution of a point 1 cm behind the wall, at the target height.

fpctl finds a controller in three ways, each imported only when it is used:

1. ``register("joint_pd", JointPD)`` in your own Python process;
2. ``fpctl compare --controllers my_module:JointPD`` on the command line (the
   current folder is searched, as ``python -m`` does);
3. an installed package that declares an entry point in the group
   ``fpctl.controllers``: its name is then known to every ``fpctl`` command.
"""

import sys
import tempfile
from pathlib import Path

from fpctl.compare import compare
from fpctl.config import Config
from fpctl.controllers import Controller, names, register


class JointPD(Controller):
    name = "joint_pd"

    def _reset(self):
        self.q_goal = None

    def _act(self, obs):
        s = self.state(obs)  # q, v, F_x, ... rebuilt from the observation
        if self.q_goal is None:
            y_star = self.arm.fk(s.q)[1] + s.y_err
            self.q_goal = self.arm.ik(self.config.wall.x + 0.01, y_star)
        return self.arm.G(s.q) + 60.0 * (self.q_goal - s.q) - 6.0 * s.v


register("joint_pd", JointPD, "joint-space PD to a point behind the wall (example)")

results = compare(["joint_pd", "hybrid"], Config(), episodes=5)
for name, r in results.items():
    a = r.aggregates
    print(f"{name:10s} pos err {a['pos_error'].mean:.4f} m, force err {a['force_error'].mean:.3f} N, "
          f"contact {a['contact_ratio'].mean:.3f}, peak |F| {a['peak_force'].mean:.1f} N")

# %%
# A package of your own
# ---------------------
# To run a controller from the shell, put it in a package and declare it in
# the package's ``pyproject.toml``:
#
# .. code-block:: toml
#
#    [project]
#    name = "fpctl-push"
#    version = "0.1"
#    dependencies = ["fpctl"]
#
#    [project.entry-points."fpctl.controllers"]
#    jacobian_push = "fpctl_push:JacobianPush"
#
# with the package's module, here ``fpctl_push.py``: a second controller, which
# pushes 15 N along ``x`` through the Jacobian and holds the target height with a
# spring and a damper:
PACKAGE = '''
import numpy as np

from fpctl.controllers import Controller


class JacobianPush(Controller):
    def _act(self, obs):
        s = self.state(obs)
        J = self.arm.J(s.q)
        f = np.array([15.0, 400.0 * s.y_err - 40.0 * (J @ s.v)[1]])
        return self.arm.G(s.q) + J.T @ f - 1.0 * s.v
'''

# %%
# ``pip install .`` then writes the entry point into the package's metadata
# (``entry_points.txt`` in its ``.dist-info`` folder), where fpctl looks it up,
# and ``fpctl compare --controllers jacobian_push,hybrid`` runs it. Here we write
# the module and that metadata by hand into a temporary folder on ``sys.path``
# (what the install would leave), so that the page builds without a network:
site = Path(tempfile.mkdtemp())
(site / "fpctl_push.py").write_text(PACKAGE)
info = site / "fpctl_push-0.1.dist-info"
info.mkdir()
(info / "METADATA").write_text("Metadata-Version: 2.1\nName: fpctl-push\nVersion: 0.1\n")
(info / "entry_points.txt").write_text("[fpctl.controllers]\njacobian_push = fpctl_push:JacobianPush\n")
sys.path.insert(0, str(site))

print("known controllers:", ", ".join(names()))
pkg = compare(["jacobian_push"], Config(), episodes=5)["jacobian_push"].aggregates
print(f"jacobian_push (an installed entry point): pos err {pkg['pos_error'].mean:.4f} m, "
      f"force err {pkg['force_error'].mean:.3f} N, contact {pkg['contact_ratio'].mean:.3f}")

# %%
# From the command line, by ``module:Class``
# ------------------------------------------
# No package is needed to run a controller from the shell: save its class in a
# module, and name it ``module:Class`` in ``--controllers``, from the folder the
# module is in. That folder is searched for the module you name and for nothing
# else. Here the same class as the package's, in a file ``my_controller.py`` of a
# fresh folder, run by the ``fpctl`` command itself:
import subprocess
import sysconfig  # where this Python's scripts, ``fpctl`` among them, are installed

folder = Path(tempfile.mkdtemp())
(folder / "my_controller.py").write_text(PACKAGE)
fpctl_exe = Path(sysconfig.get_path("scripts")) / "fpctl"
command = [str(fpctl_exe), "compare", "--controllers", "my_controller:JacobianPush,hybrid",
           "--episodes", "5", "--workers", "1", "--out", str(folder / "results")]
print("$ fpctl compare --controllers my_controller:JacobianPush,hybrid --episodes 5 --workers 1")
done = subprocess.run(command, cwd=folder, capture_output=True, text=True, check=True)
print(done.stdout.replace(str(folder), "."))

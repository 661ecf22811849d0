"""
Robustness to one perturbation at a time
========================================

Every controller is told the nominal task; the simulated plant departs from it
in one way at a time. Here the hybrid and the impedance controller meet a wall
displaced by up to 3 cm and an actuator that answers one control step late, on
a few episodes a point so that the page builds quickly (the shipped sweep, 30
episodes a point and every controller, is on the Robustness page).
"""

import tempfile
from pathlib import Path

from fpctl import robustness
from fpctl.config import Config

out = Path(tempfile.mkdtemp())
families = robustness.parse_families("wall_shift,delay", ["wall_shift=-0.03,0,0.03", "delay=0,1"])
plan = robustness.make_plan(["impedance", "hybrid"], Config(), families, [], out, episodes=3)
print(f"{len(plan.points)} points for {len(plan.rows)} rows (the nominal plant is evaluated once)")
results = robustness.run_plan(plan, workers=1)

# %%
# The report is plain data; ``write_report`` writes it as JSON, CSV, Markdown and
# one figure per metric.
report = robustness.collect(plan, results)
robustness.write_report(report, out)
print((out / "robustness.md").read_text())

# %%
# The force error against each magnitude, the nominal plant dotted. A wall
# displaced either way costs these two controllers little (they take the wall
# from the observed distance). One step of delay costs the hybrid a little and
# sets the impedance controller pressing in a limit cycle.
import matplotlib.image as mpimg
import matplotlib.pyplot as plt

plt.figure(figsize=(9, 3.5))
plt.imshow(mpimg.imread(out / "robustness_force_error.png"))
plt.axis("off")
plt.show()

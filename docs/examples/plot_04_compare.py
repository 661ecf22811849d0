"""
Running and comparing controllers
=================================

:func:`fpctl.compare.compare` runs SPEC §7's protocol (episode ``i`` starts
from reset seed ``1000 + i``) for each controller; ``fpctl compare`` is the same
from the shell and also writes CSV, JSON, Table 1 and Fig. 8. Here, 10 episodes
of the classical controllers and the MPC.
"""

import matplotlib.pyplot as plt

from fpctl.compare import compare, markdown_table
from fpctl.config import Config
from fpctl.plots import fig8

results = compare(["pid", "impedance", "hybrid", "mpc"], Config(), episodes=10, show_progress=False)
print(markdown_table(results))

# %%
# Fig. 8 of the paper, for these controllers (box plots over the episodes):
fig8(results, "fig8_example.png")
img = plt.imread("fig8_example.png")
plt.figure(figsize=(12, 3.5))
plt.imshow(img)
plt.axis("off")
plt.show()

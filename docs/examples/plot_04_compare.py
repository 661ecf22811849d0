"""
Running and comparing controllers
=================================

:func:`fpctl.compare.compare` runs task §7's protocol (episode ``i`` starts
from reset seed ``1000 + i``) for each controller; ``fpctl compare`` is the same
from the shell and also writes CSV, JSON, Table 1 and Fig. 8. Here, 10 episodes
of the classical controllers and the MPC.
"""

import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

from fpctl.compare import compare, markdown_table
from fpctl.config import Config
from fpctl.plots import fig8

results = compare(["pid", "impedance", "hybrid", "mpc"], Config(), episodes=10)
print(markdown_table(results))

# %%
# Fig. 8 of the paper, for these controllers (box plots over the episodes):
path = Path(tempfile.mkdtemp()) / "fig8.png"  # not into the source tree
fig8(results, path)
img = plt.imread(path)
plt.figure(figsize=(12, 3.5))
plt.imshow(img)
plt.axis("off")
plt.show()

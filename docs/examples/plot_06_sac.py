"""
A short SAC training run, and a shipped policy
==============================================

``fpctl train`` trains the paper's SAC (LayerNorm networks, two learning rates,
automatic entropy, the near-wall curriculum) with logs, checkpoints and an
exported policy. A real run takes 300,000 steps; here a tiny network trains for
1,500 steps to show the files it writes. Then we load a shipped policy, trained
with the paper's settings, and run it greedily.
"""

import tempfile
from pathlib import Path

from fpctl.compare import evaluate
from fpctl.config import Config
from fpctl.learn.policy import load_policy
from fpctl.learn.settings import SACSettings
from fpctl.train import train

out = Path(tempfile.mkdtemp()) / "run"
tiny = SACSettings(steps=1500, hidden1=32, hidden2=32, hidden3=16, learning_starts=500, eval_every=500,
                   eval_episodes=1, checkpoint_every=500, buffer_size=10_000)
meta = train(out, seed=0, settings=tiny)
print(sorted(p.name for p in out.iterdir()))
print((out / "evals.csv").read_text())

# %%
# The exported policy is safetensors weights plus a JSON description; loading
# runs no pickle and needs no stable-baselines3.
from fpctl.controllers.sac import shipped_policy

net, desc = load_policy(shipped_policy(42))
print(f"shipped seed-42 policy: {desc['steps']} training steps, architecture {desc['architecture']['hidden']}")
res = evaluate("sac", Config(), episodes=3)
a = res.aggregates
print(f"3 episodes: pos err {a['pos_error'].mean:.4f} m, force err {a['force_error'].mean:.3f} N, "
      f"contact {a['contact_ratio'].mean:.3f}, return {a['ret'].mean:.0f}")

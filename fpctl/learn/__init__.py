"""Learning the task: the paper's SAC, and CrossQ (not to be confused with the checkout's ``rl/`` folder of
results).

Bottom to top:

- :mod:`fpctl.learn.settings` — :class:`~fpctl.learn.settings.SACSettings` and
  :class:`~fpctl.learn.settings.CrossQSettings`, the hyperparameters of ``rl/sac.toml`` and
  ``rl/crossq.toml`` (no torch needed);
- :mod:`fpctl.learn.nets` — the paper's trunk and the exported actor,
  :class:`~fpctl.learn.nets.PolicyNet` (torch);
- :mod:`fpctl.learn.policy` — policy files: safetensors weights and a JSON description;
- :mod:`fpctl.learn.buffer` — the weight-relabelling replay buffer (stable-baselines3);
- :mod:`fpctl.learn.fast` — the compiled gradient step (torch.compile);
- :mod:`fpctl.learn.hooks` — what a training run needs of either agent;
- :mod:`fpctl.learn.sac` — :class:`~fpctl.learn.sac.PaperSAC`, the algorithm (stable-baselines3);
- :mod:`fpctl.learn.crossq` — :class:`~fpctl.learn.crossq.PaperCrossQ` (sb3-contrib), and its actor folded
  into a plain network for export;
- :mod:`fpctl.learn.checkpoint` — training checkpoints that load without pickle, of either agent
  (:func:`~fpctl.learn.checkpoint.agent_class`).

Nothing is imported here, so that reading a policy needs torch alone.
"""

"""The position–force Pareto front (paper section 4.9, Fig. 9) as a sweep of jobs.

A sweep evaluates one *family* of controllers at a set of position weights
``w_p`` (the reward's ``w_F = 1 - w_p``):

``sac``
    One SAC per weight (and training seed), trained with the weight in its reward
    by :func:`fpctl.train.train` — the paper's sweep.
``conditioned``
    One weight-conditioned policy (:class:`fpctl.env.WeightConditioned`),
    evaluated at every weight with no retraining.
``mpc``
    The MPC with its tuned cost weights rescaled: ``w_y ← w_y · w_p / 0.5`` and
    ``w_F ← w_F · (1 - w_p) / 0.5``, so that ``w_p = 0.5`` is the shipped tuning
    (with ``--ctrl-set mpc.FIELD=VALUE`` overrides on top of it, before the rescaling).
    Any controller whose class makes its settings for a weight
    (:meth:`fpctl.controllers.Controller.settings_for_weight`, the MPC's rescaling)
    is swept the same way, under its own name: a plug-in too.

Every point is an independent job whose result is written atomically to
``OUT/<family>/wp<w>_seed<s>/result.json``; a sweep that is run again skips the
points whose result exists (and resumes half-trained SAC runs from their
checkpoints). Jobs run in parallel processes on this machine (``local``) or on a
Ray cluster (``ray``; ``pip install 'fpctl[ray]'``). On a multi-machine cluster
``OUT`` must be on a file system every node sees, for checkpoints and resume;
results are also returned to the driver, which writes them itself.

After the jobs, :func:`write_report` gathers every family found under ``OUT``
and writes ``pareto.json``, ``pareto.md`` and ``fig9.png``.

The command line's ``--weights`` and ``--seeds`` are read by
``fpctl.cli._common.weights_from`` and ``seeds_from``.
"""

from fpctl.sweep.jobs import (
    FAMILIES,
    METRICS,
    Job,
    SweepError,
    check_config,
    make_jobs,
    run_job,
    run_jobs,
    weighted,
)
from fpctl.sweep.report import (
    LABELS,
    PAPER_RANGE,
    collect,
    comparison_rows,
    knee,
    label,
    markdown,
    write_report,
)

__all__ = ["FAMILIES", "LABELS", "METRICS", "PAPER_RANGE", "Job", "SweepError", "check_config", "collect",
           "comparison_rows", "knee", "label", "make_jobs", "markdown", "run_job", "run_jobs",
           "weighted", "write_report"]

"""Optuna hyperparameter sweeps over hdril's Lightning configs.

A *search space* (``sweeps/<task>/<space>.yaml``) names a base config and the config keys to
search with their ranges (the paper's Table 1 for the shipped spaces). ``hdril sweep SPACE`` runs
an Optuna study of it: every trial is a real ``hdril fit`` of the base config with the sampled
values, in its own run directory, pruned through optuna-integration's Lightning callback.

Modules, one idea each:

* :mod:`hdril.sweep.space`: reading and checking a space file (ranges, config keys).
* :mod:`hdril.sweep.storage`: storage URLs (SQLite, journal file, any SQLAlchemy URL).
* :mod:`hdril.sweep.study`: creating/resuming a study, its sampler and pruner, trial counting.
* :mod:`hdril.sweep.objective`: one trial: the fit, its callbacks, its outcome.
* :mod:`hdril.sweep.workers`: the worker processes and the trial budget shared between them.
* :mod:`hdril.sweep.results`: the best trial as a config, the summary table.
* :mod:`hdril.sweep.command`: the ``hdril sweep`` command line (a thin layer over the above).

Nothing here imports torch or Optuna at import time, so ``hdril --help`` stays fast.
"""

"""Pictures and tables for people: the ``hdril report`` dashboard and what it is made of.

``tables`` (the paper-style comparison), ``figures`` (matplotlib figures of runs), ``attention``
(the learned graph attention, appendix Fig. 2), ``dashboard`` (the self-contained HTML page),
``wandb_log`` (the same comparison in wandb), ``dataset`` and ``plots`` (figures of
demonstrations). The evaluations they draw come through ``hdril.eval.results``, the training
curves through ``hdril.run_dirs``.
"""

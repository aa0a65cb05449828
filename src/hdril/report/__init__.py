"""Pictures and tables for people: the ``hdril report`` dashboard and what it is made of.

``runs`` (evaluation directories and training curves as typed records), ``tables`` (the
paper-style comparison), ``figures`` (matplotlib figures of runs), ``attention`` (the learned
graph attention, appendix Fig. 2), ``dashboard`` (the self-contained HTML page), ``wandb_log``
(the same comparison in wandb), ``dataset`` and ``plots`` (figures of demonstrations).
"""

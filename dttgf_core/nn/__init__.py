"""Learned sub-solvers' networks, checkpoints and training (the only torch users).

Nothing outside this package and the ``pomo``/``gcn`` plug-ins imports torch,
and those plug-ins import it lazily, so registries, the API and numba-only
pipelines never pay for it.
"""

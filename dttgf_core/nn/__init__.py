"""Learned sub-solvers' networks, checkpoints, inference and training.

``config`` (training configs, version constants) is plain Python; every other
module here imports torch. Nothing outside this package and the
``pomo``/``gcn`` plug-ins imports torch, and those plug-ins import it lazily,
so registries, the API and numba-only pipelines never pay for it, and a core
install without PyTorch still lists and validates the learned solvers.

Dependencies point one way: ``dttgf_core.subsolvers`` imports this package,
never the reverse (training takes its reference tours as a parameter).
"""

"""Sub-solvers: plug-ins that solve the sampled sub-graphs.

A new sub-solver is one module here that registers a factory in
:data:`SUBSOLVERS`, plus its import line below.
"""

# Imported for their registration side effect.
from dttgf_core.subsolvers import gcn, heuristic, insertion, pomo, softdist  # noqa: F401
from dttgf_core.subsolvers.base import SUBSOLVERS, OneStageSolver, SubSolver, TwoStageSolver


def get_subsolver(name: str, **params: object) -> SubSolver:
    """Instantiate a registered sub-solver; unknown names list the valid ones."""
    return SUBSOLVERS.create(name, **params)


__all__ = ["SUBSOLVERS", "OneStageSolver", "SubSolver", "TwoStageSolver", "get_subsolver"]

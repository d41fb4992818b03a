"""Sub-solvers: plug-ins that solve the sampled sub-graphs.

A new sub-solver is one module here that registers a factory in
:data:`SUBSOLVERS`, plus its import line below.
"""

# Imported for their registration side effect.
from dttgf_core.errors import InvalidInputError
from dttgf_core.subsolvers import gcn, heuristic, insertion, pomo, softdist  # noqa: F401
from dttgf_core.subsolvers.base import SUBSOLVERS, OneStageSolver, SubSolver, TwoStageSolver


def get_subsolver(name: str, **params: object) -> SubSolver:
    """Instantiate a registered sub-solver; unknown names list the valid ones."""
    return SUBSOLVERS.create(name, **params)


def one_stage_solver(name: str, **params: object) -> OneStageSolver:
    """:func:`get_subsolver` for callers that need sub-tours; a two-stage name is refused."""
    solver = get_subsolver(name, **params)
    if not isinstance(solver, OneStageSolver):
        raise InvalidInputError("solver", f"{name!r} gives heatmaps, not tours (two-stage)")
    return solver


def two_stage_solver(name: str, **params: object) -> TwoStageSolver:
    """:func:`get_subsolver` for callers that need sub-heatmaps; a one-stage name is refused."""
    solver = get_subsolver(name, **params)
    if not isinstance(solver, TwoStageSolver):
        raise InvalidInputError("solver", f"{name!r} gives tours, not heatmaps (one-stage)")
    return solver


__all__ = ["SUBSOLVERS", "OneStageSolver", "SubSolver", "TwoStageSolver", "get_subsolver",
           "one_stage_solver", "two_stage_solver"]

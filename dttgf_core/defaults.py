"""The defaults that every front end shares: :func:`dttgf_core.solve` and
:func:`dttgf_core.bench.run_bench`, ``dttgf solve``/``dttgf bench``, and the service's
request schema (REST, and gRPC through it).

One place, so that the library, the CLI and the API cannot drift apart again
(``tests/dttgf_core/test_defaults.py`` compares every front end with this module). ``ls``
is the default decoder because it is the one that turns a time limit into tour quality: it
searches until the deadline, where ``greedy`` ends at its local optimum (the stopping rule
of every decoder is in its docstring, ``dttgf solve --help`` and ``GET /v1/solvers``).
This module imports only ``typing``, so the API process can read it without the pipeline.
"""

from typing import Final

SOLVER: Final = "softdist"
DECODER: Final = "ls"
# None: on for one-stage sub-solvers only (see dttgf_core.solve).
WARMUP: Final[bool | None] = None
SEED: Final = 0
DETERMINISTIC: Final = False
# None: no time limit, each stage ends at its own work counts (reproducible).
TIME_LIMIT: Final[float | None] = None
# The row routes start at when none is named.
HOME: Final = 0
OBJECTIVE: Final = "min_total"
# What a service job gets when its request names no time limit: a queued job must end
# (its RQ timeout and the admission's site-seconds are derived from it), so the service
# cannot take the library's "none". The host may change it (DTTGF_DEFAULT_TIME_LIMIT_S).
SERVICE_TIME_LIMIT_S: Final = 10.0

"""The plug-in defaults that every front end shares: :func:`dttgf_core.solve`,
``dttgf solve``/``dttgf bench`` and the service's request schema.

One place, so that the library, the CLI and the API cannot drift apart again. ``ls`` is
the default decoder because it is the one that turns a time limit into tour quality: it
searches until the deadline, where ``sample2opt`` and ``greedy`` end at their own work
counts (the stopping rule of every decoder is in its docstring and in ``GET /v1/solvers``).
This module imports nothing, so the API process can read it without the pipeline.
"""

SOLVER = "softdist"
DECODER = "ls"

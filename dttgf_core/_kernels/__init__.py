"""Numba kernels shared by every stage, and the rules all kernel modules follow.

Modules: :mod:`.rng` (the explicit-state random generator), :mod:`.tour` (distances,
array tours and their cyclic reversal with its undo journal), :mod:`.sampling` and
:mod:`.merging` (the sub-graph sampling and heatmap merging stages). Stage-specific
kernels live beside their wrappers (``decoders/_kernels/``, ``decoders/mcts/_kernels.py``,
``subsolvers/_kernels.py``) and import the shared ones from here.

Conventions of every kernel module in ``dttgf_core``:

* ``import numba as nb``; kernels are ``@nb.njit(cache=True)`` and compile on their first
  call (no eager signatures): one rule, and the workers' start-up preload (which runs every
  solver and decoder once) and the image's cache build already pay the compile before a
  timed call.
* Kernels are pure functions of their arguments on C-contiguous int32 / int64 / float64
  arrays; Python wrappers in the plug-in modules validate input and own the dtypes.
* Randomness comes only from an explicit int64 (3,) state (:mod:`.rng`) passed in by the
  caller, never from ``np.random`` inside a kernel: a result depends on its arguments alone,
  whatever thread runs it, and parallel loops give each item its own state.
* Names used across modules carry no leading underscore.
* numba's on-disk cache checks only the source file of the function it caches, not the
  files of the kernels it calls: after editing a shared module (this package,
  ``decoders/_kernels/``), clear the caches of the modules that import it
  (``find . -name '*.nb[ic]' -delete``, or the ``NUMBA_CACHE_DIR``).

This ``__init__`` imports no numba, so Python code may read the tolerances below without
loading the compiler.
"""

# A move must shorten a tour by more than this (in unit-square lengths). Rounding noise and
# zero-length edges (duplicate points) would otherwise let equal-cost moves cycle for ever.
GAIN_EPS = 1e-12

# Slack for comparing a length kept as a running sum of move gains over many kicks: each
# update adds a rounding error, so its drift outgrows GAIN_EPS long before the sum is
# recomputed exactly.
DRIFT_EPS = 1e-10

"""Numba kernels of the decoders (wrapped by the decoder modules and :mod:`..tours`).

Modules, in dependency order: :mod:`.grid` (spatial grid for nearest-unvisited jumps),
:mod:`.construct` (the sampling decoder over CSR or padded rows, greedy edge insertion),
:mod:`.moves` (2-opt, Or-opt, LK chains, the don't-look-bit queue), :mod:`.kopt`
(sequential k-opt), :mod:`.search` (the local-search driver, ``two_opt``, ``ils``) and
:mod:`.candidates` (heatmap and alpha-nearness candidate lists). ``mcts`` reuses the grid,
the sampler and the shared tour kernels.

Primitives that other stages use too (distances, array tours, the cyclic reversal and its
journal, the RNG) live at core level in :mod:`dttgf_core._kernels`, which also states the
conventions every kernel module follows; one reversal kernel serves the decoders, mcts and
the sub-solvers.
"""

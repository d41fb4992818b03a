"""Explicit-state random numbers for kernels: L'Ecuyer's Tausworthe-88 generator.

The state is an int64 (3,) array of three 32-bit components, advanced in place, as
pynndescent's ``tau_rand_int``. Kernels take it as an argument, so a result depends only
on the arguments, two searches in two threads never share a stream, and a ``prange`` loop
gives each item its own state (:func:`seed_state` with the item as ``stream``).

Taus88 needs components of at least 2, 8 and 16; :func:`seed_state` derives them from
(seed, stream) by splitmix64, which spreads nearby seeds over the whole state space.
"""

from __future__ import annotations

import numba as nb
import numpy as np

# Smallest valid component per Tausworthe register (L'Ecuyer 1996).
_MIN = (2, 8, 16)
_MASK32 = 0xFFFFFFFF


@nb.njit(cache=True, inline="always")
def _splitmix64(x):
    """The splitmix64 output for counter x (uint64); uint64 throughout, as numba would turn
    mixed signed/unsigned arithmetic into float64."""
    z = x + np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@nb.njit(cache=True)
def seed_state(seed, stream):
    """A fresh int64 (3,) Taus88 state for (seed, stream), both int64; callable from Python
    and from kernels. Different streams of one seed are independent generators."""
    x = _splitmix64(np.uint64(seed)) ^ _splitmix64(np.uint64(stream) + np.uint64(0x5851F42D))
    state = np.empty(3, dtype=np.int64)
    for r in range(3):
        x = _splitmix64(x + np.uint64(r))
        v = np.int64(x >> np.uint64(32))
        state[r] = v if v >= _MIN[r] else v + _MIN[r]
    return state


def state_from(gen: np.random.Generator) -> np.ndarray:
    """A Taus88 state (int64 (3,)) drawn from a numpy Generator, for Python callers that
    already hold one: the same Generator state gives the same kernel stream."""
    return seed_state(np.int64(gen.integers(2**63 - 1)), np.int64(0))


@nb.njit(cache=True, inline="always")
def next_u32(state):
    """Advance ``state`` one step; a uniform integer in [0, 2^32) as int64."""
    s0 = state[0]
    s1 = state[1]
    s2 = state[2]
    s0 = (((s0 & 4294967294) << 12) & _MASK32) ^ ((((s0 << 13) & _MASK32) ^ s0) >> 19)
    s1 = (((s1 & 4294967288) << 4) & _MASK32) ^ ((((s1 << 2) & _MASK32) ^ s1) >> 25)
    s2 = (((s2 & 4294967280) << 17) & _MASK32) ^ ((((s2 << 3) & _MASK32) ^ s2) >> 11)
    state[0] = s0
    state[1] = s1
    state[2] = s2
    return s0 ^ s1 ^ s2


@nb.njit(cache=True, inline="always")
def rand(state):
    """A uniform float64 in [0, 1) (32 random bits)."""
    return next_u32(state) * 2.3283064365386963e-10


@nb.njit(cache=True, inline="always")
def randint(state, n):
    """A uniform integer in [0, n) for 1 <= n < 2^31, by multiply-shift (bias <= n / 2^32)."""
    return (next_u32(state) * np.int64(n)) >> 32

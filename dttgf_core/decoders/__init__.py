"""Decoders: plug-ins that turn the global heatmap into a tour.

A new decoder is one module here that registers a factory in :data:`DECODERS`,
plus its import line below.
"""

# Imported for their registration side effect.
from dttgf_core.decoders import greedy, ls, mcts, sample2opt  # noqa: F401
from dttgf_core.decoders.base import DECODERS, Decoder


def get_decoder(name: str, **params: object) -> Decoder:
    """Instantiate a registered decoder; unknown names list the valid ones."""
    return DECODERS.create(name, **params)


__all__ = ["DECODERS", "Decoder", "get_decoder"]

"""ASGI entry point: ``uvicorn app.main:app``."""

import gc

from app.api.main import create_app

# Allocations (net of frees) between two young-generation collections; the default is 700.
GC_YOUNG_THRESHOLD = 10_000


def tune_gc() -> None:
    """The cyclic collector of an API process, set for its load (docs/decisions.md §29).
    A submit allocates a few thousand container objects, nearly all freed by reference
    counting, so the default threshold ran a young collection every few requests, and each
    older collection walked the ~100,000 objects of the imported modules and schemas. What
    exists once the app is built is moved out of the collector's sight (``gc.freeze``), and
    young collections run every ``GC_YOUNG_THRESHOLD`` net allocations; cycles are still
    collected."""
    gc.collect()
    gc.freeze()
    gc.set_threshold(GC_YOUNG_THRESHOLD, 10, 10)


app = create_app()
tune_gc()

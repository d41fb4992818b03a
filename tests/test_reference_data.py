"""The stored reference data agrees with itself (see tests/data/README.md)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.naive import is_permutation, tour_length

DATA = Path(__file__).parent / "data"


def test_lkh3_tsp200_tour_has_the_stored_length() -> None:
    doc = json.loads((DATA / "lkh3_tsp200.json").read_text())
    coords = np.array(doc["coords"], dtype=np.float64)
    tour = np.array(doc["lkh3_tour"], dtype=np.int64)
    assert coords.shape == (200, 2) and np.isfinite(coords).all()
    assert is_permutation(tour, 200)
    # The naive sum adds in another order than numpy: equal up to rounding.
    assert tour_length(coords, tour) == pytest.approx(doc["lkh3_length"], rel=1e-12)

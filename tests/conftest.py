"""Fixtures shared by the whole suite."""

from __future__ import annotations

import os
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def fu_data_dir() -> Path:
    """Fu et al.'s test sets and lkh3_reference.tsv, from ``$DTTGF_DATA_DIR``.

    The data is not in the repository, so a test that needs it fails (rather than
    skips) without it: a silent skip would let a missing data set pass CI.
    """
    from dttgf_core.bench import DATA_CONTENTS, DATA_ENV, SETS

    value = os.environ.get(DATA_ENV)
    if not value:
        pytest.fail(f"this test needs ${DATA_ENV}: a directory holding {DATA_CONTENTS} "
                    "(.ci/run sets it)")
    path = Path(value)
    missing = [f for f in [*(f for f, _ in SETS.values()), "lkh3_reference.tsv"]
               if not (path / f).is_file()]
    if missing:
        pytest.fail(f"${DATA_ENV}={path} lacks {', '.join(missing)}; it must hold "
                    f"{DATA_CONTENTS}")
    return path

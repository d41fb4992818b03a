"""Pointers into docs/decisions.md name sections that exist."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DECISIONS = ROOT / "docs" / "decisions.md"
SOURCES = ("dttgf_core", "app", "workers", "benchmarks", "tests")


def _pointers() -> list[tuple[Path, int]]:
    out = []
    for top in SOURCES:
        for path in (ROOT / top).rglob("*.py"):
            text = path.read_text(encoding="utf-8")
            # "docs/decisions.md §4 and §5" points at both sections.
            for ref in re.finditer(r"docs/decisions\.md((?:[ ,]*(?:and )?§\d+)+)", text):
                out += [(path, int(n)) for n in re.findall(r"§(\d+)", ref.group(1))]
    return out


# Section numbers taken by a branch that is not merged yet: the sections may skip them
# until it lands (none now).
RESERVED: set[int] = set()


def test_every_decision_pointer_names_a_section() -> None:
    numbers = [int(n) for n in re.findall(r"^## (\d+)\. ", DECISIONS.read_text(), re.M)]
    assert len(numbers) == len(set(numbers)), f"a section number is used twice: {numbers}"
    sections = set(numbers)
    assert sections | RESERVED == set(range(1, max(sections | RESERVED) + 1)), \
        "sections are numbered 1..N"
    pointers = _pointers()
    assert pointers, "the modules that implement a decision point to it"
    missing = [(str(p.relative_to(ROOT)), n) for p, n in pointers if n not in sections]
    assert not missing

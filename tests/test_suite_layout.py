"""The suite collects as a whole: test files are found by basename (rootdir-relative, no packages), so
two test files with one basename in different folders break collection of the whole suite."""

from collections import Counter
from pathlib import Path


def test_test_file_basenames_are_unique():
    here = Path(__file__).resolve().parent
    names = Counter(p.name for p in here.rglob("test_*.py"))
    assert len(names) > 50
    assert not [n for n, c in names.items() if c > 1], [n for n, c in names.items() if c > 1]

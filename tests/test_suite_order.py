"""The default suite's order on an xdist worker: the long files first (tests/conftest.py)."""

from dataclasses import dataclass
from pathlib import Path

from tests.conftest import SECONDS_BY_FILE, TESTS, _longest_first


@dataclass
class _Item:
    path: Path
    nodeid: str


def _items(*files_and_counts):
    return [_Item(TESTS / name, f"tests/{name}::test_{k}")
            for name, count in files_and_counts for k in range(count)]


def test_every_file_the_table_names_exists():
    assert [name for name in SECONDS_BY_FILE if not (TESTS / name).is_file()] == []


def test_the_long_files_go_first_each_whole_and_in_its_own_order():
    items = _items(("engine/test_validation.py", 150), ("experiments/test_paper.py", 3),
                   ("models/test_tiny.py", 2), ("engine/test_sqp.py", 4))
    _longest_first(items)
    files = [item.path.relative_to(TESTS).as_posix() for item in items]
    # named by their seconds (24, 14), then the rest at 0.01 s a test (1.5, 0.02)
    assert list(dict.fromkeys(files)) == ["experiments/test_paper.py", "engine/test_sqp.py",
                                          "engine/test_validation.py", "models/test_tiny.py"]
    assert [item.nodeid.rsplit("_", 1)[1] for item in items[:3]] == ["0", "1", "2"]


def test_an_item_outside_tests_is_ranked_by_its_node_ids_file():
    outside = _Item(TESTS.parent / "test_scratch.py", "test_scratch.py::test_0")
    items = [outside, *_items(("experiments/test_paper.py", 1))]
    _longest_first(items)
    assert items[-1] is outside

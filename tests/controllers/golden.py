"""Golden runs: one stored closed loop per controller, to guard determinism across versions.

Case I, 100 steps, the paper's settings (rDMPC with t_max = 10 s, so that no timing can
change its path). The files are ``tests/data/golden/<controller>.csv``, trajectory.csv
without its timing column. After a change that is meant to move them, regenerate with

    python -m tests.controllers.golden --write

and say in the commit why they moved.
"""

from __future__ import annotations

import csv
import io
import sys
from pathlib import Path

from experiments.results import trajectory_csv
from experiments.runs import RunConfig, run

FOLDER = Path(__file__).parents[1] / "data" / "golden"
CONTROLLERS = ("bsc", "nmpc", "dmpc", "mdmpc", "rdmpc")
#: Columns that measure the machine, not the algorithm.
TIMING = ("solve_wall_ms",)


def golden_rows(controller: str) -> list[dict[str, str]]:
    """The rows of a fresh golden run, timing columns dropped."""
    config = RunConfig(controller=controller, trajectory="sine", steps=100,
                       time_budget=10.0 if controller == "rdmpc" else 0.1)
    text = trajectory_csv(run(config))
    rows = list(csv.DictReader(io.StringIO(text)))
    return [{k: v for k, v in row.items() if k not in TIMING} for row in rows]


def stored_rows(controller: str) -> list[dict[str, str]]:
    """The stored golden rows."""
    with open(FOLDER / f"{controller}.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def write() -> None:
    """Regenerate every golden file."""
    FOLDER.mkdir(parents=True, exist_ok=True)
    for controller in CONTROLLERS:
        rows = golden_rows(controller)
        with open(FOLDER / f"{controller}.csv", "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        print(f"wrote {FOLDER / controller}.csv ({len(rows)} rows)")


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        raise SystemExit("usage: python -m tests.controllers.golden --write")
    write()

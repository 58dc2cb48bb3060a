"""rDMPC on the wall clock in fresh processes: the runs whose step 0 or 1 fell back.

``python tools/wall_clock_cold_runs.py [RUNS]`` starts ``RUNS`` (default 20) fresh
``sqpmpc simulate --controller rdmpc --clock wall`` processes on the usual numba cache,
and counts the runs whose step 0 or step 1 reads a fallback in trajectory.csv. Anything
compiled or loaded is ready before step 0 (``simulate()`` warms the controller up), so
on an idle machine the count should be 0. Run it on an idle machine: on a loaded one a
real overrun of the 0.1 s budget is possible.
"""

from __future__ import annotations

import csv
import subprocess
import sys
import tempfile
from pathlib import Path

from sqpmpc.controllers.status import StepStatus

ROOT = Path(__file__).resolve().parents[1]


def first_statuses(out: Path) -> list[str]:
    """The status of steps 0 and 1 of the run written to ``out``."""
    with open(out / "trajectory.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return [rows[0]["status"], rows[1]["status"]]


def main(runs: int) -> int:
    """Run ``runs`` fresh processes; print each one's first statuses and the count."""
    fell_back = 0
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(runs):
            out = Path(tmp) / f"run{k}"
            subprocess.run([sys.executable, "-m", "experiments.cli", "simulate", "--controller",
                            "rdmpc", "--clock", "wall", "--steps", "5", "--out", str(out)],
                           cwd=ROOT, check=True, capture_output=True)
            statuses = first_statuses(out)
            fell_back += any(StepStatus.parse(s).fell_back for s in statuses)
            print(f"run {k}: steps 0, 1: {', '.join(statuses)}", flush=True)
    print(f"{fell_back} of {runs} fresh-process runs fell back at step 0 or 1")
    return fell_back


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20)

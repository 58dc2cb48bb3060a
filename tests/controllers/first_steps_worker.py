"""The numba kernels a run's steps compile or load, in a fresh process.

``python -m tests.controllers.first_steps_worker CONTROLLER CLOCK`` runs 5 steps of
CONTROLLER on Case I and prints, as JSON, the numba dispatchers that gained an overload
(compiled, or loaded from numba's cache) inside a step's ``command``, after
``simulate()``'s warm-up. A step that pays for a compile or a cache load is listed.
"""

from __future__ import annotations

import gc
import json
import sys

from numba.core.registry import CPUDispatcher

from experiments.runs import RunConfig, build_controller, run


def overloads() -> dict[str, int]:
    """The compiled or cache-loaded signatures of every numba dispatcher, by name."""
    return {f"{d.py_func.__module__}.{d.py_func.__qualname__}": len(d.overloads)
            for d in gc.get_objects() if isinstance(d, CPUDispatcher)}


def main(controller: str, clock: str) -> None:
    """Run 5 steps; print what each step's command compiled or loaded."""
    loaded: list[list[str]] = []

    def make(config, vehicle, reference, law):
        built = build_controller(config, vehicle, reference, law)
        command = built.command

        def counted(t, x):
            before = overloads()
            out = command(t, x)
            loaded.append(sorted(n for n, k in overloads().items() if k > before.get(n, 0)))
            return out
        built.command = counted
        return built

    run(RunConfig(controller=controller, steps=5, clock=clock), make_controller=make)
    print(json.dumps({"warm_up": loaded[0], "steps": loaded[1:]}))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])

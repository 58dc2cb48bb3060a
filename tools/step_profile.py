"""Where the Python time of one NMPC step goes: a per-phase breakdown, medians over steps.

Usage (from a checkout, ``PYTHONPATH`` at it)::

    python tools/step_profile.py [--steps 600] [--rounds 3] [--form command|step]
                                 [--reference compiled|python|both]

Case I, N = 5, condensed, the compiled OSQP path, default settings: a closed loop of
``--steps`` steps after an untimed warm-up. ``--reference python`` hands the controller
the reference as a user's own of Python only (its bound ``states`` and ``forces``, no
compiled lookup), so the step looks it up in Python; ``both`` runs the two in each
round, one after the other, and prints a column each. Each round first times the step alone, with
one probe around the compiled call only, so that ``python`` (the step's time beyond its
compiled calls) carries no probe of its own; then it times every phase that exists in
this tree (:data:`PHASES`; absent names are skipped, so the tool profiles any revision)
with a probe each, the probe's own cost subtracted. Phases nest (a solve holds its
compiled call); each phase's time is inclusive of the phases below it, and ``other`` is
the step's time outside its top-level phases. The medians are printed in microseconds.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections import defaultdict

import numpy as np

#: (label, owner, attribute, depth): the callables timed, by where they live. The owner
#: names an object of the run (``controller``, ``solver``, ``driver``, ``safe``,
#: ``reference``) or a module (``nmpc``, ``sqp``).
PHASES = (
    ("measurement", "nmpc", "measurement", 1),
    ("warm start (shift)", "controller", "warm_start", 1),
    ("plan", "controller", "plan", 1),
    ("reference lookup", "reference", "states", 2),
    ("solver.solve", "solver", "solve", 2),
    ("load inputs", "solver", "_load", 3),
    ("options", "solver", "_options", 3),
    ("compiled call", "driver", "_loop", 3),
    ("result assembly", "solver", "_finish", 3),
    ("refusal checks", "controller", "_refusal", 1),
    ("step stats", "nmpc", "_stats", 1),
    ("safe command + allocation", "safe", "command", 1),
    # the step path (NMPC.step and NMPC.command on it)
    ("_step", "controller", "_step", 1),
    ("reference lookup", "reference", "states", 2),
    ("initial guess", "controller", "_reference_thrusts", 2),
    ("solver.step", "solver", "step", 2),
    ("solver.step_at", "solver", "step_at", 2),
    ("compiled call", "driver", "_loop", 3),
    ("_settled", "controller", "_settled", 2),
    ("step_outcome", "solver", "step_outcome", 3),
    ("status after clipping", "safe", "status", 3),
    ("step_summary", "solver", "step_summary", 1),
)

_COMPILED = (("driver", "_loop"),)


def _unique() -> list[tuple]:
    """:data:`PHASES` with each label once (its first place)."""
    seen: set[str] = set()
    return [p for p in PHASES if not (p[0] in seen or seen.add(p[0]))]


class PythonReference:
    """A reference of Python only: the bound methods of one, without its compiled lookup."""

    def __init__(self, reference) -> None:
        self.name, self.states, self.forces = reference.name, reference.states, reference.forces


def _controller(kind: str):
    from models.falcon import FALCON, Backstepping, FalconReference, FalconVehicle
    from models.trajectories import trajectory_by_name
    from sqpmpc.controllers import NMPC

    reference = FalconReference(trajectory_by_name("sine"), FALCON, 200.0)
    given = reference if kind == "compiled" else PythonReference(reference)
    vehicle = FalconVehicle()
    controller = NMPC(vehicle, given, horizon=5, law=Backstepping(reference))
    assert controller.solver.compiled and controller.solver.formulation == "condensed"
    return controller, vehicle, given


def _owners(controller, reference) -> dict:
    import sqpmpc.controllers.nmpc as nmpc
    import sqpmpc.sqp as sqp

    return {"controller": controller, "solver": controller.solver,
            "driver": controller.solver._driver, "safe": controller.safe,
            "reference": reference, "nmpc": nmpc, "sqp": sqp}


class _Probe:
    """Replaces ``owner.attribute`` by a timed call; sums ns per step into ``totals``."""

    def __init__(self, owner, attribute: str, label: str, totals) -> None:
        self.owner, self.attribute, self.label = owner, attribute, label
        self.original = getattr(owner, attribute)
        self.own = attribute in vars(owner)  #: a module's, or an instance's own attribute
        original, clock = self.original, time.perf_counter_ns

        def timed(*args, **kwargs):
            start = clock()
            try:
                return original(*args, **kwargs)
            finally:
                totals[label] += clock() - start

        setattr(owner, attribute, timed)

    def remove(self) -> None:
        if self.own:
            setattr(self.owner, self.attribute, self.original)
        else:
            delattr(self.owner, self.attribute)  # the class's method shows again


def _probe_cost_ns() -> float:
    """The median cost of one probe around a call that does nothing (ns)."""
    class Empty:
        def call(self):
            return None
    totals: defaultdict[str, int] = defaultdict(int)
    empty = Empty()
    plain, probed = [], []
    for _ in range(3):
        for samples, wrap in ((plain, False), (probed, True)):
            probe = _Probe(empty, "call", "x", totals) if wrap else None
            for _ in range(2000):
                start = time.perf_counter_ns()
                empty.call()
                samples.append(time.perf_counter_ns() - start)
            if probe is not None:
                probe.remove()
    return statistics.median(probed) - statistics.median(plain)


def _run(form: str, steps: int, probes: tuple,
         kind: str) -> tuple[list[int], list[dict[str, int]], list[str]]:
    """One closed loop; per step its total ns and the ns of each probed phase; the probes.

    A phase that a step did not call is absent from its dict.
    """
    from models.falcon import step as plant

    controller, vehicle, reference = _controller(kind)
    out = np.zeros(vehicle.n_thrusters + 3) if form == "step" else None
    x = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    controller.command(0.0, x)  # untimed: the warm-up simulate() does
    controller.reset()  # a new driver: the probes go on after it
    owners = _owners(controller, reference)
    totals: defaultdict[str, int] = defaultdict(int)
    installed, seen = [], set()
    for label, o, a in probes:
        if hasattr(owners[o], a) and (o, a) not in seen:  # a phase both paths share: once
            seen.add((o, a))
            installed.append(_Probe(owners[o], a, label, totals))
    per_step, phases = [], []
    for k in range(steps):
        totals.clear()
        start = time.perf_counter_ns()
        if form == "step":
            controller.step(k * 0.1, x, out)
            tau = out[vehicle.n_thrusters:]
        else:
            tau = controller.command(k * 0.1, x).tau
        per_step.append(time.perf_counter_ns() - start)
        phases.append(dict(totals))
        x = plant(x, tau)
    for probe in installed:
        probe.remove()
    labels = [probe.label for probe in installed]
    return per_step[20:], phases[20:], labels  # the first steps grow the reference's tables


def _round(form: str, steps: int, kind: str, probe_ns: float, step_us: list,
           python_us: list, by_phase: defaultdict) -> None:
    """One round of one reference kind: the step alone, then its phases."""
    compiled = tuple((label, o, a) for label, o, a, _ in PHASES if (o, a) in _COMPILED)
    every = tuple((label, o, a) for label, o, a, _ in PHASES)
    totals, phases, _ = _run(form, steps, compiled, kind)
    for total, phase in zip(totals, phases, strict=True):
        inner = sum(phase.values())
        step_us.append(total / 1e3)
        python_us.append((total - inner - probe_ns * len(phase)) / 1e3)
    totals, phases, labels = _run(form, steps, every, kind)
    for total, phase in zip(totals, phases, strict=True):
        for label in labels:  # a phase this step did not call: 0
            by_phase[label].append((phase[label] - probe_ns) / 1e3 if label in phase else 0.0)
        top = sum(phase[label] for label, _, _, depth in _unique() if depth == 1
                  and label in phase)
        by_phase["other"].append((total - top - probe_ns * len(phase)) / 1e3)


def main() -> None:
    """Parse the options, run the rounds, print the medians."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=600)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--form", choices=("command", "step"), default="command")
    parser.add_argument("--reference", choices=("compiled", "python", "both"),
                        default="compiled")
    args = parser.parse_args()
    kinds = ("compiled", "python") if args.reference == "both" else (args.reference,)
    probe_ns = _probe_cost_ns()
    step_us: dict = {kind: [] for kind in kinds}
    python_us: dict = {kind: [] for kind in kinds}
    by_phase: dict = {kind: defaultdict(list) for kind in kinds}
    for _ in range(args.rounds):
        for kind in kinds:
            _round(args.form, args.steps, kind, probe_ns, step_us[kind], python_us[kind],
                   by_phase[kind])
    print(f"form {args.form}, {args.rounds} x {args.steps} steps, probe cost "
          f"{probe_ns:.0f} ns (subtracted); reference lookup: {', '.join(kinds)}")

    def row(label: str, values: dict) -> None:
        print(f"{label:<32}" + "".join(f"{statistics.median(values[k]):>11.1f}" for k in kinds)
              + " us")

    print(f"{'':<32}" + "".join(f"{kind:>11}" for kind in kinds))
    row("step (no phase probes)", step_us)
    row("  python beyond compiled calls", python_us)
    for label, _, _, depth in _unique():
        if any(any(by_phase[kind].get(label, ())) for kind in kinds):  # called at all
            row("  " * depth + label, {kind: by_phase[kind][label] for kind in kinds})
    row("  other", {kind: by_phase[kind]["other"] for kind in kinds})


if __name__ == "__main__":
    main()

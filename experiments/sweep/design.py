"""What a sweep runs: a full-factorial grid times seeded initial offsets, one id per run."""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass, field, fields

import numpy as np

from sqpmpc.clock import CLOCKS
from sqpmpc.controllers import CONTROLLERS
from sqpmpc.controllers.distributed import CONTRACTIONS
from sqpmpc.errors import InvalidParameterError, unknown_name
from sqpmpc.validation import positive_float, positive_int

from ..runs import (
    APPLIES_TO,
    COORDINATION_FIELDS,
    DISTRIBUTED,
    CoordinationSettings,
    RunConfig,
    check_coordination,
    coordination_defaults,
    flag,
)

#: The grid's dimensions, each a tuple of at least one value.
DIMENSIONS = ("controllers", "trajectories", "horizons", "plant_errors", "disturbance_scales",
              "backends")
#: Design options that only some controllers read: the RunConfig field each one sets.
OPTION_FIELDS = {"horizons": "horizon", "backends": "backend", "rti": "rti",
                 "contraction": "contraction", "clock": "clock", "time_budget": "time_budget",
                 **{name: name for name in COORDINATION_FIELDS}}


@dataclass(frozen=True)
class SweepDesign(CoordinationSettings):
    """A full-factorial grid over the named dimensions, times ``seeds`` initial offsets.

    Offset k (k = 0 .. seeds - 1) is drawn once from ``numpy.random.default_rng((seed, k))``
    uniformly in the given ranges about the reference's initial state x_d(0), and shared
    by every grid point, so that controllers are compared from the same initial states.
    The backstepping controller has no horizon or QP backend: it runs once per remaining
    grid point.
    """

    controllers: tuple[str, ...] = ("bsc", "mdmpc")
    trajectories: tuple[str, ...] = ("sine",)
    horizons: tuple[int, ...] = (5,)
    plant_errors: tuple[float, ...] = (0.0,)  #: hydrodynamic error fractions, 0 to 0.5
    disturbance_scales: tuple[float, ...] = (0.0,)  #: multiples of the paper's w; 0 is none
    backends: tuple[str, ...] = ("osqp",)
    seeds: int = 1
    position_offset: float = 1.0  #: x and y offsets uniform in +- this (m)
    heading_offset: float = 0.5  #: psi offset uniform in +- this (rad)
    velocity_offset: float = 0.2  #: u, v (m/s) and r (rad/s) offsets uniform in +- this
    steps: int = 300
    seed: int = 0
    rti: bool = False  #: NMPC runs use the real-time iteration (one QP per step)
    contraction: str = "sampled"  #: mDMPC/rDMPC contraction: sampled or paper
    clock: str = "cost"  #: rDMPC's clock: cost (repeatable) or wall
    time_budget: float = RunConfig.time_budget  #: rDMPC's t_max (s)

    def __post_init__(self) -> None:
        positive_float(self.time_budget, "time budget (s)")
        check_coordination(self)
        if self.contraction not in CONTRACTIONS:
            raise unknown_name("contraction form", self.contraction, CONTRACTIONS)
        if self.clock not in CLOCKS:
            raise unknown_name("clock", self.clock, CLOCKS)
        for name in self.controllers:
            if name not in CONTROLLERS:
                raise unknown_name("controller", name, CONTROLLERS)
        from models.trajectories import trajectory_by_name

        for name in self.trajectories:
            trajectory_by_name(name)
        for dimension in DIMENSIONS:
            if not getattr(self, dimension):
                raise InvalidParameterError(
                    f"sweep dimension {dimension} is empty; give at least one value")
        for N in self.horizons:
            positive_int(N, "horizon N")
        for e in self.plant_errors:
            if not (isinstance(e, (int, float)) and 0.0 <= e <= 0.5):
                raise InvalidParameterError(
                    f"plant error must be in [0, 0.5], got {e!r}; pass fractions such as 0,0.2")
        for s in self.disturbance_scales:
            positive_float(s, "disturbance scale", allow_zero=True)
        positive_int(self.seeds, "seeds")
        positive_int(self.steps, "steps")
        for name in ("position_offset", "heading_offset", "velocity_offset"):
            positive_float(getattr(self, name), f"{name.replace('_', ' ')}", allow_zero=True)

    def offsets(self) -> np.ndarray:
        """(seeds, 6) initial-state offsets [dx, dy, dpsi, du, dv, dr]."""
        half = np.array(
            [self.position_offset] * 2 + [self.heading_offset] + [self.velocity_offset] * 3)
        return np.array(
            [np.random.default_rng((self.seed, k)).uniform(-half, half) for k in range(self.seeds)])

    def runs(self) -> list[SweepRun]:
        """Every run of the design, in a fixed order."""
        out, seen = [], set()
        offsets = self.offsets()
        grid = itertools.product(*(getattr(self, d) for d in DIMENSIONS))
        for (ctrl, traj, N, err, dist, backend), k in itertools.product(grid, range(self.seeds)):
            if ctrl == "bsc":
                N, backend = 0, ""
            spec = SweepRun(
                ctrl, traj, int(N), float(err), float(dist), backend, k,
                tuple(float(v) for v in offsets[k]), self.steps,
                self.rti and ctrl == "nmpc",
                self.contraction if ctrl in ("mdmpc", "rdmpc") else "paper",
                self.clock if ctrl == "rdmpc" else "wall",
                self.time_budget if ctrl == "rdmpc" else RunConfig.time_budget,
                **self._coordination_of(ctrl),
            )
            if spec.run_id not in seen:
                seen.add(spec.run_id)
                out.append(spec)
        return out

    def _coordination_of(self, controller: str) -> dict:
        """The coordination fields of a run: the design's if it is distributed, else defaults."""
        if controller not in DISTRIBUTED:
            return coordination_defaults()
        return {name: getattr(self, name) for name in COORDINATION_FIELDS}


def inapplicable_to_design(design: SweepDesign, given) -> str:
    """Why an option in ``given`` (design field names) reaches none of the design's runs, or ''."""
    for name in sorted(set(given) & set(OPTION_FIELDS)):
        users = APPLIES_TO[OPTION_FIELDS[name]]
        if not set(users) & set(design.controllers):
            return (f"{flag(name)} applies to {', '.join(users)} only, and the sweep runs "
                    f"{', '.join(design.controllers)}; drop it or add {users[0]} to "
                    "--controllers")
    return ""


@dataclass(frozen=True)
class SweepRun(CoordinationSettings):
    """The inputs of one run; ``horizon`` 0 and ``backend`` "" for the backstepping law."""

    controller: str
    trajectory: str
    horizon: int
    plant_error: float
    disturbance_scale: float
    backend: str
    seed: int
    offset: tuple[float, ...]  #: [dx, dy, dpsi, du, dv, dr] from x_d(0)
    steps: int
    rti: bool = False  #: NMPC with the real-time iteration
    contraction: str = "paper"  #: mDMPC/rDMPC contraction form (others: "paper", unused)
    clock: str = "wall"  #: rDMPC's clock (others: "wall", unused)
    time_budget: float = RunConfig.time_budget  #: rDMPC's t_max (s; others: the default)
    run_id: str = field(init=False)

    def __post_init__(self) -> None:
        inputs = {f.name: getattr(self, f.name) for f in fields(self) if f.init}
        # runs of designs from before these options (no RTI, the paper's contraction,
        # rDMPC on the wall clock) keep their ids, so an old sweep still resumes
        if not self.rti:
            del inputs["rti"]
        if self.contraction == "paper":
            del inputs["contraction"]
        if self.clock == "wall":
            del inputs["clock"]
        if self.time_budget == RunConfig.time_budget:
            del inputs["time_budget"]
        # likewise runs at the default coordination and network: only a field set enters
        for name, default in coordination_defaults().items():
            if inputs[name] == default:
                del inputs[name]
        key = json.dumps(inputs, sort_keys=True)
        object.__setattr__(self, "run_id", hashlib.sha1(key.encode()).hexdigest()[:16])


def run_config(spec: SweepRun, x0: np.ndarray) -> RunConfig:
    """The closed loop of one sweep run from the initial state ``x0``."""
    return RunConfig(
        controller=spec.controller,
        trajectory=spec.trajectory,
        steps=spec.steps,
        horizon=spec.horizon or 5,
        plant_error=spec.plant_error,
        disturbance="paper" if spec.disturbance_scale > 0 else "none",
        disturbance_scale=spec.disturbance_scale or 1.0,
        initial_state=tuple(float(v) for v in x0),
        backend=spec.backend or "osqp",
        rti=spec.rti,
        contraction=spec.contraction if spec.controller in ("mdmpc", "rdmpc") else "sampled",
        clock=spec.clock if spec.controller == "rdmpc" else "cost",
        time_budget=spec.time_budget,
        **{name: getattr(spec, name) for name in COORDINATION_FIELDS},
    )

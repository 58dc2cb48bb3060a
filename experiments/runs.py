"""One closed-loop run of the Falcon, configured by name: the composition of models and engine."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from models.bluerov2 import BlueROV2
from models.falcon import Backstepping, FalconReference, FalconVehicle, step
from models.trajectories import PlanarTrajectory, load_class, trajectory_by_name
from sqpmpc.clock import CLOCKS
from sqpmpc.controllers import CONTROLLERS, DMPC, MDMPC, NMPC, RDMPC, BacksteppingController
from sqpmpc.controllers.communication import Communication
from sqpmpc.controllers.coordination import Coordination
from sqpmpc.controllers.distributed import CONTRACTIONS
from sqpmpc.errors import InvalidParameterError, unknown_name
from sqpmpc.qp import make_backend
from sqpmpc.simulation import NoDisturbance, SimulationResult, simulate
from sqpmpc.sqp import HESSIANS
from sqpmpc.validation import as_array, positive_float, positive_int

#: x(0) of Section 5.1.
PAPER_INITIAL_STATE = (0.5, 0.0, 0.0, 0.0, 0.0, 0.0)
DISTURBANCES = ("none", "paper")
#: Plausibility limits of a run: N a 0.1 s period can afford, and the plant error (100%).
MAX_HORIZON = 200
#: Vehicles by name (``--vehicle``).
VEHICLES: dict[str, type[FalconVehicle]] = {"falcon": FalconVehicle, "bluerov2": BlueROV2}
MAX_PLANT_ERROR = 1.0
#: The MPC controllers: every controller but the backstepping law.
MPC = tuple(c for c in CONTROLLERS if c != "bsc")
#: The distributed controllers and the fields only they read: coordination, network, gap.
DISTRIBUTED = ("dmpc", "mdmpc", "rdmpc")
_DISTRIBUTED_ONLY = ("coordination", "passes", "coordination_tolerance", "damping", "latency",
                     "jitter", "loss", "loss_seed", "diagnose_gap")
_RDMPC_ONLY = ("time_budget", "adapt_horizon", "i_sqp_max", "delta_i1", "delta_i2",
               "apply_late", "clock")
#: The RunConfig fields that only some controllers read, and those controllers
#: (:func:`build_controller`); every controller reads the other fields.
APPLIES_TO: dict[str, tuple[str, ...]] = {
    "horizon": MPC, "backend": MPC, "formulation": MPC, "hessian": MPC,
    "rti": ("nmpc",), "parallel": ("dmpc",),
    **dict.fromkeys(_DISTRIBUTED_ONLY, DISTRIBUTED),
    "contraction": ("mdmpc", "rdmpc"), **dict.fromkeys(_RDMPC_ONLY, ("rdmpc",)),
}


def flag(name: str) -> str:
    """The command-line option of a RunConfig field."""
    return "--" + name.replace("_", "-")


def inapplicable(config: RunConfig, given) -> str:
    """Why an option in ``given`` (field names) does not apply to ``config``, or ''."""
    for name in sorted(given):
        users = APPLIES_TO.get(name, CONTROLLERS)
        if config.controller not in users:
            return (f"{flag(name)} applies to {', '.join(users)} only, not to "
                    f"{config.controller}; drop it or pass --controller {users[0]}")
    if "disturbance_scale" in given and config.disturbance == "none":
        return ("--disturbance-scale scales the paper's disturbance, and the run has none; "
                "drop it or pass --disturbance paper")
    return ""


class CyclicDisturbance:
    """w(t) = [a_1 sin(w_1 t), a_2 cos(w_2 t), a_3 sin(w_3 t)] (N, N, N m), Section 5.3.

    The paper's is ``a = (20, 30, 20)``, ``w = (1, 0.5, 0.2)`` rad/s; ``scale`` multiplies it.
    """

    name = "paper"

    def __init__(self, scale: float = 1.0, amplitudes=(20.0, 30.0, 20.0),
                 frequencies=(1.0, 0.5, 0.2)) -> None:
        self.scale = positive_float(scale, "disturbance scale", allow_zero=True)
        self.amplitudes = np.asarray(amplitudes, dtype=np.float64) * self.scale
        self.frequencies = np.asarray(frequencies, dtype=np.float64)

    def __call__(self, t: float) -> np.ndarray:
        """w(t) (N, N, N m)."""
        a, w = self.amplitudes, self.frequencies
        return np.array([a[0] * math.sin(w[0] * t), a[1] * math.cos(w[1] * t),
                         a[2] * math.sin(w[2] * t)])


@dataclass(frozen=True, kw_only=True)
class CoordinationSettings:
    """The distributed controllers' coordination and network (docs/coordination.md).

    One declaration for every settings record that carries them (a run, a sweep's design
    and runs, the bench); keyword-only, so that a record's own fields keep their order.
    """

    #: the distributed controllers' coordination (None: DMPC's jacobi, mDMPC's gauss-seidel)
    coordination: str | None = None
    passes: int = 1  #: coordination passes per sampling instant
    coordination_tolerance: float | None = None  #: passes stop once no force moves more (N)
    damping: float = 1.0  #: w of each pass, in (0, 1]
    #: the neighbours' plans arrive this many sampling periods late (Figs 11-12: 1)
    latency: int = 0
    jitter: int = 0  #: and up to this many more, drawn uniformly
    loss: float = 0.0  #: the probability that a plan does not arrive
    loss_seed: int = 0  #: of the network's draws


@dataclass(frozen=True)
class RunConfig(CoordinationSettings):
    """Settings of one run; the defaults are the paper's (docs/model.md)."""

    controller: str = "bsc"  #: bsc, nmpc, dmpc, mdmpc or rdmpc
    #: sine (Case I), eight (Case II), circle, spline, a module:Class path, or an object
    trajectory: str | PlanarTrajectory = "sine"
    #: falcon, bluerov2, or a module:Class path to a FalconVehicle of your own
    vehicle: str = "falcon"
    steps: int = 300  #: closed-loop steps (30 s at delta = 0.1 s)
    horizon: int = 5  #: prediction horizon N (ignored by bsc)
    plant_error: float = 0.0  #: hydrodynamic error of the plant (0.2 for Section 5.3)
    #: multiplies the vehicle's input weight R of (8) (the paper's 1e-4 on the Falcon)
    input_weight_scale: float = 1.0
    disturbance: str = "none"  #: none or paper (the cyclic w of Section 5.3)
    disturbance_scale: float = 1.0  #: multiplies the paper's disturbance
    initial_state: tuple[float, ...] = PAPER_INITIAL_STATE  #: x(0) = [x, y, psi, u, v, r]
    backend: str = "osqp"  #: QP backend
    diagnose_gap: bool = False  #: each step also solves the centralized problem (the gap)
    parallel: bool = False  #: DMPC solves its three subproblems concurrently (thread pool)
    time_budget: float = 0.1  #: rDMPC t_max (s)
    adapt_horizon: bool = False  #: rDMPC also adapts N
    i_sqp_max: int = 500  #: rDMPC's initial i_SQP,max (Algorithm 3)
    delta_i1: int = 10  #: rDMPC's Delta i_1, the cap's fall on an overrun
    delta_i2: int = 10  #: rDMPC's Delta i_2, its rise on a step under alpha t_max
    apply_late: bool = False  #: rDMPC applies a step that overran t_max (the paper's choice)
    dt: float = 0.1  #: sampling period (s)
    method: str = "euler"  #: discretization of model and plant
    formulation: str = "auto"  #: QP of each SQP iteration: condensed, sparse or auto
    hessian: str = "gauss-newton"  #: Hessian of the QPs: gauss-newton or exact
    rti: bool = False  #: NMPC with the real-time iteration (one QP per step)
    contraction: str = "sampled"  #: mDMPC/rDMPC contraction: sampled or paper (18d)-(20d)
    #: rDMPC's clock: cost (deterministic, sqpmpc.clock.CostModel) or wall (real time)
    clock: str = "cost"
    extra: dict = field(default_factory=dict, compare=False)  #: free-form labels for summary.json

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise unknown_name("controller", self.controller, CONTROLLERS)
        if self.disturbance not in DISTURBANCES:
            raise unknown_name("disturbance", self.disturbance, DISTURBANCES)
        positive_int(self.steps, "steps")
        positive_int(self.horizon, "horizon N")
        if self.horizon > MAX_HORIZON:
            raise InvalidParameterError(
                f"horizon N = {self.horizon} is implausible for a 0.1 s sampling period "
                f"({self.horizon * self.dt:g} s ahead; the distributed controllers take ~0.3 s "
                f"a step at N = 80); pass N <= {MAX_HORIZON}")
        positive_float(self.dt, "dt (s)")
        positive_float(self.time_budget, "time budget (s)")
        for name in ("i_sqp_max", "delta_i1", "delta_i2"):
            positive_int(getattr(self, name), name)
        check_coordination(self)  # the coordination and network fail here, before any run
        positive_float(self.disturbance_scale, "disturbance scale", allow_zero=True)
        positive_float(self.input_weight_scale, "input weight scale")
        if not (np.isfinite(self.plant_error) and self.plant_error > -1):
            raise InvalidParameterError(
                "plant error must be a fraction greater than -1 (0.2 for 20%), "
                f"got {self.plant_error!r}")
        if self.plant_error > MAX_PLANT_ERROR:
            raise InvalidParameterError(
                f"plant error {self.plant_error!r} is {self.plant_error:.0%}: above 100% is "
                "implausible; it is a fraction, so pass 0.2 for 20%")
        as_array(self.initial_state, "initial state", (6,))
        make_backend(self.backend)  # unknown names fail here, before any run
        vehicle_class(self.vehicle)
        if self.contraction not in CONTRACTIONS:
            raise unknown_name("contraction form", self.contraction, CONTRACTIONS)
        if self.clock not in CLOCKS:
            raise unknown_name("clock", self.clock, CLOCKS)
        if self.hessian not in HESSIANS:
            raise unknown_name("Hessian", self.hessian, HESSIANS)
        if self.rti and self.controller != "nmpc":
            raise InvalidParameterError(f"--rti applies to nmpc, got controller "
                                        f"{self.controller!r}; drop --rti or use nmpc")
        if isinstance(self.trajectory, str):
            trajectory_by_name(self.trajectory)
        elif not isinstance(self.trajectory, PlanarTrajectory):
            raise InvalidParameterError(
                "trajectory must be a name, a module:Class path or a PlanarTrajectory, got "
                f"{type(self.trajectory).__name__}")


#: The distributed controllers' coordination and network: fields of the same names and
#: defaults in RunConfig, the sweep's SweepDesign and SweepRun, and the bench's BenchConfig.
COORDINATION_FIELDS = tuple(f.name for f in fields(CoordinationSettings))


def coordination_defaults() -> dict:
    """Each of :data:`COORDINATION_FIELDS` at RunConfig's default."""
    return {f.name: f.default for f in fields(CoordinationSettings)}


def check_coordination(settings) -> None:
    """Refuse, one line each, a bad value of ``settings``' :data:`COORDINATION_FIELDS`.

    The one check of these options, for ``simulate``, ``sweep`` and ``bench`` alike.
    """
    _network(settings)
    Coordination(settings.coordination or "jacobi", settings.passes,
                 settings.coordination_tolerance, settings.damping)


def _network(config) -> Communication:
    """The distributed controllers' network of ``config``."""
    return Communication(config.latency, config.jitter, config.loss, config.loss_seed)


def _distributed_options(config: RunConfig) -> dict:
    """The keywords of a distributed controller: its coordination, network and gap."""
    options: dict[str, object] = {
        "passes": config.passes, "tolerance": config.coordination_tolerance,
        "damping": config.damping, "communication": _network(config),
        "diagnose_gap": config.diagnose_gap}
    if config.coordination is not None:
        options["coordination"] = config.coordination
    return options


def build_controller(config: RunConfig, vehicle: FalconVehicle, reference: FalconReference,
                     law: Backstepping):
    """The controller named by ``config``."""
    N, backend, form = config.horizon, config.backend, config.formulation
    hessian = config.hessian
    if config.controller == "bsc":
        return BacksteppingController(vehicle, law)
    if config.controller == "nmpc":
        return NMPC(vehicle, reference, horizon=N, law=law, backend=backend, formulation=form,
                    hessian=hessian, rti=config.rti)
    if config.controller == "dmpc":
        return DMPC(vehicle, reference, horizon=N, law=law, backend=backend, formulation=form,
                    hessian=hessian, parallel=config.parallel, **_distributed_options(config))
    if config.controller == "mdmpc":
        return MDMPC(vehicle, reference, law=law, horizon=N, backend=backend, formulation=form,
                     hessian=hessian, contraction=config.contraction,
                     **_distributed_options(config))
    return RDMPC(vehicle, reference, law=law, horizon=N, backend=backend, formulation=form,
                 hessian=hessian, contraction=config.contraction, t_max=config.time_budget,
                 adapt_horizon=config.adapt_horizon, apply_late=config.apply_late,
                 clock=config.clock, i_max=config.i_sqp_max, delta_i1=config.delta_i1,
                 delta_i2=config.delta_i2, **_distributed_options(config))


def vehicle_class(name: str) -> type[FalconVehicle]:
    """The vehicle class by name, or at a ``module:Class`` path.

    It must be a FalconVehicle: the 3-DOF model class of docs/model.md. Other models go
    through the engine's API directly (docs/your-own-vehicle.md).
    """
    if ":" in name:
        cls = load_class(name, "vehicle")
    elif name in VEHICLES:
        cls = VEHICLES[name]
    else:
        raise unknown_name("vehicle", name, [*VEHICLES, "module:Class"])
    if not (isinstance(cls, type) and issubclass(cls, FalconVehicle)):
        raise InvalidParameterError(f"vehicle {name!r} must be a FalconVehicle subclass; "
                                    "see docs/your-own-vehicle.md for other models")
    return cls


def _trajectory(config: RunConfig) -> PlanarTrajectory:
    if isinstance(config.trajectory, str):
        return trajectory_by_name(config.trajectory)
    return config.trajectory


def run(config: RunConfig, progress=None, make_controller=None) -> SimulationResult:
    """Simulate one closed loop; the plant carries ``config.plant_error``.

    ``make_controller(config, vehicle, reference, law)``, if given, builds the controller
    in place of :func:`build_controller` (the studies' variants of a controller).
    """
    duration = config.steps * config.dt + (config.horizon + 2) * config.dt
    vehicle = vehicle_class(config.vehicle)(dt=config.dt, method=config.method)
    vehicle.r_weight *= config.input_weight_scale  # before any controller reads it
    model = vehicle.parameters
    trajectory = _trajectory(config)
    reference = FalconReference(trajectory, model, duration, sample_period=config.dt)
    law = Backstepping(reference, model)
    controller = (make_controller or build_controller)(config, vehicle, reference, law)
    plant_parameters = model.with_hydrodynamic_error(config.plant_error)
    disturbance = (CyclicDisturbance(config.disturbance_scale) if config.disturbance == "paper"
                   else NoDisturbance(vehicle.n_force))

    def plant_step(x, tau):
        return step(x, tau, plant_parameters, config.dt, config.method)

    meta = {
        "controller": config.controller,
        "trajectory": trajectory.name,
        "vehicle": config.vehicle,
        "horizon": None if config.controller == "bsc" else config.horizon,
        "plant_error": config.plant_error,
        "input_weight_scale": config.input_weight_scale,
        "disturbance": config.disturbance,
        "disturbance_scale": config.disturbance_scale,
        "initial_state": list(map(float, config.initial_state)),
        "backend": None if config.controller == "bsc" else config.backend,
        **({"coordination": controller.coordination.scheme, "passes": config.passes,
            "coordination_tolerance": config.coordination_tolerance, "damping": config.damping,
            "latency": config.latency, "jitter": config.jitter, "loss": config.loss,
            "loss_seed": config.loss_seed, "diagnose_gap": config.diagnose_gap}
           if config.controller in DISTRIBUTED else {}),
        "parallel": config.parallel if config.controller == "dmpc" else None,
        "time_budget": config.time_budget if config.controller == "rdmpc" else None,
        "apply_late": config.apply_late if config.controller == "rdmpc" else None,
        **({"adapt_horizon": config.adapt_horizon, "i_sqp_max": config.i_sqp_max,
            "delta_i1": config.delta_i1, "delta_i2": config.delta_i2}
           if config.controller == "rdmpc" else {}),
        **_clock_meta(controller),
        "method": config.method,
        "formulation": None if config.controller == "bsc" else config.formulation,
        "thrust_limit": vehicle.thrust_limit,
        **config.extra,
    }
    return simulate(plant_step, controller, reference, np.asarray(config.initial_state, float),
                    config.steps, config.dt, channels=vehicle.channels, disturbance=disturbance,
                    meta=meta, progress=progress)


def _clock_meta(controller) -> dict:
    """The clock a controller decides by, whether its run repeats, and the cost model."""
    clock = getattr(controller, "clock", None) if controller.name == "rdmpc" else None
    if clock is None:
        return {"clock": None, "repeatable": True}
    model = None if clock.model is None else asdict(clock.model)
    return {"clock": clock.name, "repeatable": bool(clock.repeatable), "cost_model": model}


def run_and_write(config: RunConfig, out_dir: Path, plots: bool = True, progress=None) -> dict:
    """Run and write the result files into ``out_dir``; returns the summary."""
    from .results import write_result

    return write_result(run(config, progress), Path(out_dir), plots=plots)

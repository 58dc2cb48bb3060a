"""Every bad input at the boundaries gets a package error: expected, given, fix."""

import re

import numpy as np
import pytest

from experiments.runs import RunConfig
from models.falcon import (
    FALCON,
    Backstepping,
    FalconDynamics,
    FalconReference,
    FalconVehicle,
    step,
)
from models.falcon.parameters import FalconParameters
from models.trajectories import Circle, ClosedSpline, Sinusoid, load_class, trajectory_by_name
from sqpmpc.controllers import DMPC, MDMPC, NMPC, RDMPC, BacksteppingController
from sqpmpc.errors import (
    DimensionError,
    InvalidParameterError,
    NonFiniteError,
    SQPMPCError,
    TrajectoryError,
    UnknownNameError,
)
from sqpmpc.ocp import OCP
from sqpmpc.qp import make_backend
from sqpmpc.simulation import simulate
from sqpmpc.sqp import SQPSettings, SQPSolver
from tests.problems import LinearDynamics

VEHICLE = FalconVehicle()
REFERENCE = FalconReference(trajectory_by_name("sine"), FALCON)
LAW = Backstepping(REFERENCE)
DYN = VEHICLE.thrust_dynamics()
I6, I4 = np.eye(6), np.eye(4)


def says(message: str, fragment: str) -> bool:
    """Whether ``message`` holds ``fragment`` as words, not glued to letters either side."""
    return re.search(rf"(?<![A-Za-z]){re.escape(fragment)}(?![A-Za-z])", message) is not None


def _ocp(**changes):
    args = dict(dynamics=DYN, horizon=5, Q=I6, R=I4, P=I6, lb=-500.0, ub=500.0) | changes
    return OCP(**args)


def _controllers():
    return [
        BacksteppingController(VEHICLE, LAW),
        NMPC(VEHICLE, REFERENCE),
        NMPC(VEHICLE, REFERENCE, rti=True),
        DMPC(VEHICLE, REFERENCE),
        MDMPC(VEHICLE, REFERENCE, law=LAW),
        RDMPC(VEHICLE, REFERENCE, law=LAW),
    ]


class _NaNTrajectory(Sinusoid):
    name = "nan-after-5s"

    def derivatives(self, t):
        D = super().derivatives(t)
        D[:, np.asarray(t) > 5.0] = np.nan
        return D


def _solve(n_general=0, **data):
    """One solve of a small OCP from the origin, with ``data`` passed to it."""
    return SQPSolver(_ocp(n_general=n_general)).solve(np.zeros(6), np.zeros((6, 6)), **data)


def _sweep(**changes):
    from experiments.sweep import SweepDesign

    return SweepDesign(**changes)


def _cyclic(**changes):
    from experiments.runs import CyclicDisturbance

    return CyclicDisturbance(**changes)


def _prepared() -> SQPSolver:
    solver = SQPSolver(_ocp())
    solver.prepare(np.zeros(6), np.zeros((6, 6)))
    return solver


# (what is wrong, the call, the error class, fragments: what was given and how to fix it)
API_CASES = [
    ("N < 1", lambda: NMPC(VEHICLE, REFERENCE, horizon=0), InvalidParameterError,
     ["got 0", "at least 1"]),
    (
        "N not an integer",
        lambda: MDMPC(VEHICLE, REFERENCE, law=LAW, horizon=2.5),
        InvalidParameterError,
        ["got 2.5", "whole number"],
    ),
    (
        "delta = 0",
        lambda: FalconDynamics(FALCON, dt=0.0),
        InvalidParameterError,
        ["got 0", "0.1 s"],
    ),
    ("delta < 0 in a run", lambda: RunConfig(dt=-0.1), InvalidParameterError, ["got -0.1", "> 0"]),
    (
        "negative weight",
        lambda: _ocp(Q=-I6),
        InvalidParameterError,
        ["positive semidefinite", "-1", "nonnegative"],
    ),
    (
        "rows passed to an OCP built without them",
        lambda: SQPSolver(_ocp()).solve(np.zeros(6), np.zeros((6, 6)), G=np.ones((1, 20)),
                                        g=np.ones(1)),
        DimensionError,
        ["this OCP has n_general = 0", "build it with n_general > 0 to pass G, g"],
    ),
    (
        "a NaN bound",
        lambda: _ocp(lb=np.nan),
        InvalidParameterError,
        ["lb", "NaN"],
    ),
    (
        "a massless yaw inertia",
        lambda: FalconParameters(I_z=0.0),
        InvalidParameterError,
        ["FalconParameters.I_z must be positive", "got 0.0", "makes the model unstable"],
    ),
    (
        "added mass beyond the mass",
        lambda: FalconParameters(X_udot=1.0, m=0.5),
        InvalidParameterError,
        ["M_udot = m - added mass must be positive", "got -0.5", "keep X_udot below m"],
    ),
    (
        "a sweep over an unknown controller",
        lambda: _sweep(
            controllers=("lqr",)),
        UnknownNameError,
        ["controller", "'lqr'", "nmpc"],
    ),
    (
        "a thruster matrix of rank 2",
        lambda: FalconVehicle(B=np.array([[1.0, 1, 0, 0], [1.0, 1, 0, 0], [0, 0, 1.0, 1]])),
        InvalidParameterError,
        ["rank 3", "every force needs a thruster"],
    ),
    (
        "a negative OSQP tolerance",
        lambda: make_backend("osqp", eps_abs=-1e-6),
        InvalidParameterError,
        ["eps_abs must be positive", "-1e-06"],
    ),
    (
        "an OSQP tolerance of 0",
        lambda: make_backend("osqp", eps_rel=0.0),
        InvalidParameterError,
        ["eps_rel must be positive", "got 0.0"],
    ),
    (
        "an infinite OSQP tolerance",
        lambda: make_backend("osqp", eps_rel=np.inf),
        InvalidParameterError,
        ["eps_rel must be positive"],
    ),
    (
        "an OSQP setting that does not exist",
        lambda: make_backend("osqp", eps_abss=1e-6),
        InvalidParameterError,
        ["unrecognized OSQP settings ['eps_abss']", "eps_abs"],
    ),
    (
        "non-symmetric weight",
        lambda: _ocp(P=I6 + np.triu(np.ones((6, 6)), 1)),
        InvalidParameterError,
        ["symmetric", "(W + W.T) / 2"],
    ),
    (
        "singular R",
        lambda: _ocp(R=np.zeros(4)),
        InvalidParameterError,
        ["R must be positive definite", "positive weight"],
    ),
    (
        "lb > ub",
        lambda: _ocp(lb=1.0, ub=-1.0),
        InvalidParameterError,
        ["lb = 1.0 > ub = -1.0", "swap"],
    ),
    ("weight of the wrong size", lambda: _ocp(Q=np.eye(5)), DimensionError, ["(6, 6)", "(5, 5)"]),
    (
        "x0 of the wrong shape",
        lambda: SQPSolver(_ocp()).solve(np.zeros(5), np.zeros((6, 6))),
        DimensionError,
        ["x0 must have shape (6,)", "(5,)"],
    ),
    (
        "U0 of the wrong shape",
        lambda: SQPSolver(_ocp()).solve(np.zeros(6), np.zeros((6, 6)), U0=np.zeros((4, 4))),
        DimensionError,
        ["5 x 4", "(4, 4)", "None"],
    ),
    (
        "NaN in the reference",
        lambda: SQPSolver(_ocp()).solve(np.zeros(6), np.full((6, 6), np.nan)),
        NonFiniteError,
        ["x_ref", "nan", "finite values"],
    ),
    (
        "NaN in a long reference: the array summarized",
        lambda: SQPSolver(_ocp(horizon=60)).solve(np.zeros(6), np.full((61, 6), np.nan)),
        NonFiniteError,
        ["x_ref", "...", "finite values"],
    ),
    (
        "parameters of the wrong shape, named",
        lambda: SQPSolver(_ocp()).solve(np.zeros(6), np.zeros((6, 6)), params=np.zeros((5, 2))),
        DimensionError,
        ["params", "(5, 2)"],
    ),
    (
        "G without g, to an OCP built without rows",
        lambda: SQPSolver(_ocp()).solve(np.zeros(6), np.zeros((6, 6)), G=np.ones((1, 20))),
        DimensionError,
        ["n_general = 0", "build it with n_general > 0"],
    ),
    (
        "NaN in the parameters",
        lambda: FalconParameters(m=float("nan")),
        InvalidParameterError,
        ["FalconParameters.m", "nan", "FALCON"],
    ),
    (
        "negative damping",
        lambda: FalconParameters(D_u=-1.0),
        InvalidParameterError,
        ["D_u", "-1.0", "a negative mass or damping makes the model unstable"],
    ),
    (
        "plant error <= -1",
        lambda: FALCON.with_hydrodynamic_error(-2.0),
        InvalidParameterError,
        ["-2.0", "0.2 for 20%"],
    ),
    (
        "an infinite plant error",
        lambda: FALCON.with_hydrodynamic_error(np.inf),
        InvalidParameterError,
        ["plant error must be a finite number", "got inf"],
    ),
    (
        "stopping trajectory",
        lambda: FalconReference(Sinusoid(speed=0.0), FALCON, duration=20.0),
        TrajectoryError,
        ["Assumption 1"],
    ),
    (
        "unknown trajectory",
        lambda: trajectory_by_name("nope"),
        UnknownNameError,
        ["'nope'", "sine, eight"],
    ),
    (
        "unknown controller",
        lambda: RunConfig(controller="lqr"),
        UnknownNameError,
        ["'lqr'", "mdmpc"],
    ),
    (
        "unknown backend",
        lambda: NMPC(VEHICLE, REFERENCE, horizon=5, backend="gurobi"),
        UnknownNameError,
        ["'gurobi'", "installed: osqp"],
    ),
    (
        "unknown discretization",
        lambda: FalconDynamics(FALCON, method="rk45"),
        UnknownNameError,
        ["'rk45'", "euler"],
    ),
    (
        "unknown discretization of a vehicle",
        lambda: FalconVehicle(method="x"),
        UnknownNameError,
        ["unknown discretization method 'x'", "euler, rk4"],
    ),
    (
        "NaN in the initial state",
        lambda: RunConfig(initial_state=(np.nan, 0, 0, 0, 0, 0)),
        NonFiniteError,
        ["initial state", "nan"],
    ),
    (
        "bad SQP setting",
        lambda: SQPSettings(max_iter=0),
        InvalidParameterError,
        ["max_iter", "got 0"],
    ),
    (
        "a circle of negative radius",
        lambda: Circle(radius=-1.0),
        InvalidParameterError,
        ["circle radius must be positive (m)", "-1.0"],
    ),
    ("a circle of infinite radius", lambda: Circle(radius=np.inf), InvalidParameterError,
     ["circle radius", "inf"]),
    ("a circle of zero radius", lambda: Circle(radius=0.0), InvalidParameterError,
     ["circle radius must be positive (m)", "got 0.0"]),
    (
        "a run's plant error of -100%: no damping left",
        lambda: RunConfig(plant_error=-1.0),
        InvalidParameterError,
        ["greater than -1 (0.2 for 20%)", "got -1.0"],
    ),
    (
        "a class path that does not load",
        lambda: load_class("no_such_module:Craft", "vehicle"),
        InvalidParameterError,
        ["vehicle 'no_such_module:Craft'", "pass module:Class with the module on the Python path"],
    ),
    (
        "the real-time iteration on the exact Hessian",
        lambda: SQPSolver(_ocp(), hessian="exact").prepare(np.zeros(6), np.zeros((6, 6))),
        InvalidParameterError,
        ["the real-time iteration uses the Gauss-Newton Hessian", "hessian='exact'"],
    ),
    (
        "NMPC's real-time iteration on the exact Hessian",
        lambda: NMPC(VEHICLE, REFERENCE, hessian="exact", rti=True),
        InvalidParameterError,
        ["real-time iteration uses the Gauss-Newton Hessian", "hessian='exact'"],
    ),
    (
        "a model's input map without three rows",
        lambda: FalconDynamics(FALCON, input_map=np.ones((2, 3))),
        InvalidParameterError,
        ["input_map must have shape (3, nu)", "got (2, 3)"],
    ),
    ("an OSQP rho of 0", lambda: make_backend("osqp", rho=0.0), InvalidParameterError,
     ["OSQP rho must be positive", "got 0.0"]),
    (
        "a run's plant error of -150%",
        lambda: RunConfig(plant_error=-1.5),
        InvalidParameterError,
        ["greater than -1", "got -1.5"],
    ),
    (
        "an unknown disturbance",
        lambda: RunConfig(disturbance="storm"),
        UnknownNameError,
        ["disturbance", "'storm'", "none, paper"],
    ),
    (
        "rDMPC's deadline past its budget",
        lambda: RDMPC(VEHICLE, REFERENCE, law=LAW, deadline_fraction=1.5),
        InvalidParameterError,
        ["deadline_fraction must be in (0, 1]", "got 1.5"],
    ),
    (
        "an unknown contraction form",
        lambda: MDMPC(VEHICLE, REFERENCE, law=LAW, contraction="sideways"),
        UnknownNameError,
        ["contraction form", "'sideways'", "paper"],
    ),
    ("a run's horizon of 0", lambda: RunConfig(horizon=0), InvalidParameterError,
     ["horizon N", "got 0"]),
    (
        "a run's unknown Hessian",
        lambda: RunConfig(hessian="newton"),
        UnknownNameError,
        ["Hessian", "'newton'", "gauss-newton"],
    ),
    (
        "a vehicle class that is not a FalconVehicle",
        lambda: RunConfig(vehicle="models.trajectories:Circle"),
        InvalidParameterError,
        ["must be a FalconVehicle subclass", "see docs/your-own-vehicle.md for other models"],
    ),
    (
        "the compiled path for a model without C kernels",
        lambda: SQPSolver(OCP(LinearDynamics(np.eye(2), np.eye(2)), 3, np.eye(2), np.eye(2),
                              np.eye(2), -1.0, 1.0), compiled=True),
        InvalidParameterError,
        ["compiled=True cannot run", "the model offers no C kernels "
         "(sqpmpc.dynamics.CompiledDynamics)"],
    ),
    ("a negative thrust weight", lambda: FalconVehicle(r_weight=-1.0), InvalidParameterError,
     ["r_weight", "got -1.0"]),
    (
        "a trajectory that is a number",
        lambda: RunConfig(trajectory=3.0),
        InvalidParameterError,
        ["a name, a module:Class path or a PlanarTrajectory", "got float"],
    ),
    (
        "a reference asked for at a time that is not finite",
        lambda: REFERENCE.states(np.array([0.0, np.nan]), np.zeros(6)),
        NonFiniteError,
        ["reference times must be finite seconds", "check the time passed to the controller"],
    ),
    (
        "rDMPC's initial iteration limit of 0",
        lambda: RDMPC(VEHICLE, REFERENCE, law=LAW, i_max=0),
        InvalidParameterError,
        ["initial i_SQP,max", "got 0"],
    ),
    (
        "rDMPC budget <= 0",
        lambda: RDMPC(VEHICLE, REFERENCE, law=LAW, t_max=0.0),
        InvalidParameterError,
        ["t_max", "got 0.0"],
    ),
    (
        "a spline through a repeated waypoint",
        lambda: ClosedSpline([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]),
        InvalidParameterError,
        ["consecutive waypoints must differ", "waypoints 1 and 2", "[1.0, 0.0]",
         "drop the repeat"],
    ),
    (
        "a spline whose last waypoint repeats the first",
        lambda: ClosedSpline([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 0.0]]),
        InvalidParameterError,
        ["waypoints 3 and 0", "the last waypoint must not repeat the first"],
    ),
    (
        "an unknown discretization",
        lambda: FalconDynamics(FALCON, method="midpoint"),
        UnknownNameError,
        ["unknown discretization method 'midpoint'", "euler, rk4"],
    ),
    ("an OCP horizon of 0", lambda: _ocp(horizon=0), InvalidParameterError,
     ["horizon N must be an integer >= 1", "got 0"]),
    (
        "a lower bound of +inf",
        lambda: _ocp(lb=np.array([0.0, np.inf, 0.0, 0.0]), ub=np.inf),
        InvalidParameterError,
        ["bounds must admit a finite input", "stage 0, input 1", "lb = inf",
         "use -inf for no lower bound"],
    ),
    (
        "an upper bound of -inf",
        lambda: _ocp(lb=-np.inf, ub=-np.inf),
        InvalidParameterError,
        ["stage 0, input 0", "ub = -inf", "inf for no upper bound"],
    ),
    (
        "a run's unknown controller",
        lambda: RunConfig(controller="lqr"),
        UnknownNameError,
        ["unknown controller 'lqr'", "bsc, nmpc, dmpc, mdmpc, rdmpc"],
    ),
    (
        "a run's unknown contraction form",
        lambda: RunConfig(controller="mdmpc", contraction="sideways"),
        UnknownNameError,
        ["unknown contraction form 'sideways'", "paper"],
    ),
    (
        "RTI asked of a distributed controller",
        lambda: RunConfig(controller="dmpc", rti=True),
        InvalidParameterError,
        ["--rti applies to nmpc", "got controller 'dmpc'", "drop --rti or use nmpc"],
    ),
    (
        "the exact Hessian of the RK4 model",
        lambda: FalconDynamics(FALCON, method="rk4").stage_hessians(
            np.zeros(6), np.zeros((3, 3)), np.zeros((3, 9)), np.zeros((3, 6))),
        InvalidParameterError,
        ["implemented for the explicit Euler step", "got method 'rk4'",
         "use method='euler' for the exact Hessian"],
    ),
    (
        "a trajectory that turns NaN",
        lambda: FalconReference(_NaNTrajectory(), FALCON, duration=20.0),
        NonFiniteError,
        ["trajectory 'nan-after-5s' gives NaN or inf on [0, 20.0] s"],
    ),
    (
        "a spline through two waypoints",
        lambda: ClosedSpline([[0.0, 0.0], [1.0, 0.0]]),
        InvalidParameterError,
        ["waypoints must have shape (n >= 3, 2)", "got (2, 2)",
         "pass at least three (x, y) points in metres"],
    ),
    (
        "a spline through a NaN waypoint",
        lambda: ClosedSpline([[0.0, 0.0], [1.0, np.nan], [0.0, 1.0]]),
        NonFiniteError,
        ["waypoints must be finite", "waypoint 1 is [1.0, nan]"],
    ),
    (
        "a sweep's unknown contraction form",
        lambda: _sweep(
            contraction="sideways"),
        UnknownNameError,
        ["unknown contraction form 'sideways'", "sampled, paper"],
    ),
    (
        "rDMPC's alpha of 1",
        lambda: RDMPC(VEHICLE, REFERENCE, law=LAW, alpha=1.0),
        InvalidParameterError,
        ["alpha must be in [0, 1)", "got 1.0"],
    ),
    (
        "rDMPC's shortest horizon beyond its horizon",
        lambda: RDMPC(VEHICLE, REFERENCE, law=LAW, horizon=5, min_horizon=9),
        InvalidParameterError,
        ["min_horizon (9) must not exceed the horizon N (5)"],
    ),
    (
        "an OCP over something that is not a model",
        lambda: _ocp(dynamics="falcon"),
        InvalidParameterError,
        ["dynamics must provide nx, nu, n_params, rollout and linearize", "got 'falcon'"],
    ),
    (
        "an OCP with rows solved without them",
        lambda: SQPSolver(_ocp(n_general=2)).solve(np.zeros(6), np.zeros((6, 6))),
        DimensionError,
        ["this OCP has n_general = 2 rows", "pass G and g"],
    ),
    (
        "a Clarabel tolerance of 0",
        lambda: make_backend("clarabel", tol_feas=0.0),
        InvalidParameterError,
        ["Clarabel tol_feas must be positive", "got 0.0"],
    ),
    (
        "an OSQP iteration cap of 0",
        lambda: make_backend("osqp", max_iter=0),
        InvalidParameterError,
        ["OSQP max_iter must be an integer >= 1", "got 0"],
    ),
    (
        "a backtracking factor of 1",
        lambda: SQPSettings(backtrack=1.0),
        InvalidParameterError,
        ["backtrack must be in (0, 1)", "got 1.0"],
    ),
    (
        "an Armijo constant of 0.5",
        lambda: SQPSettings(armijo=0.5),
        InvalidParameterError,
        ["armijo must be below 0.5", "got 0.5"],
    ),
    (
        "a rounding fraction of 0",
        lambda: SQPSettings(decrease_rtol=0.0),
        InvalidParameterError,
        ["decrease_rtol must be a finite number > 0", "got 0.0"],
    ),
    (
        "a rounding fraction of the whole cost",
        lambda: SQPSettings(decrease_rtol=1.0),
        InvalidParameterError,
        ["decrease_rtol must be below 1", "got 1.0"],
    ),
    (
        "an unknown SQP Hessian",
        lambda: SQPSolver(_ocp(), hessian="bfgs"),
        UnknownNameError,
        ["unknown Hessian 'bfgs'", "gauss-newton, exact"],
    ),
    (
        "compiled neither auto, True nor False",
        lambda: SQPSolver(_ocp(), compiled="yes"),
        InvalidParameterError,
        ["compiled must be 'auto', True or False", "got 'yes'"],
    ),
    (
        "an initial state that is not numeric",
        lambda: SQPSolver(_ocp()).solve(np.zeros(6), np.zeros((6, 6)), U0=[["a"] * 4] * 5),
        DimensionError,
        ["U0 must be numeric", "not strings or objects"],
    ),
    (
        "RTI feedback at a state of the wrong shape",
        lambda: _prepared().feedback(np.zeros(5)),
        DimensionError,
        ["x0 must have shape (6,)", "got (5,)"],
    ),
    (
        "a weight given as one number that is negative",
        lambda: _ocp(Q=-1.0),
        InvalidParameterError,
        ["Q must be positive semidefinite", "-1"],
    ),
    (
        "rDMPC's horizon step Delta i_2 of 0",
        lambda: RDMPC(VEHICLE, REFERENCE, law=LAW, delta_i2=0),
        InvalidParameterError,
        ["Delta i_2 must be an integer >= 1", "got 0"],
    ),
    (
        "rows of the wrong shape",
        lambda: SQPSolver(_ocp(n_general=2)).solve(np.zeros(6), np.zeros((6, 6)),
                                                   G=np.ones((2, 19)), g=np.ones(2)),
        DimensionError,
        ["G must have shape (2, 20)", "(2, 19)"],
    ),
    (
        "an RTI preparation at a NaN state",
        lambda: SQPSolver(_ocp()).prepare(np.full(6, np.nan), np.zeros((6, 6))),
        NonFiniteError,
        ["x0 must be finite"],
    ),
    (
        "a model rolled out with parameters for too few stages",
        lambda: DYN.rollout(np.zeros(6), np.zeros((5, 4)), np.zeros((3, 9))),
        DimensionError,
        ["(N, 9) = ((6,), (5, 4), (5, 9)) for this model", "got ((6,), (5, 4), (3, 9))"],
    ),
    (
        "a model rolled out from a single input",
        lambda: DYN.rollout(np.zeros(6), 0.0, np.zeros((5, 9))),
        DimensionError,
        ["x0, U and params must have shapes", "got ((6,), (), (5, 9))"],
    ),
    (
        "a solve's iteration limit of 0",
        lambda: SQPSolver(_ocp()).solve(np.zeros(6), np.zeros((6, 6)), max_iter=0),
        InvalidParameterError,
        ["max_iter must be an integer >= 1", "got 0"],
    ),
    (
        "a trajectory class path that does not load",
        lambda: trajectory_by_name("no_such_module:Path"),
        InvalidParameterError,
        ["cannot load the trajectory 'no_such_module:Path'"],
    ),
    (
        "an unknown trajectory",
        lambda: trajectory_by_name("square"),
        UnknownNameError,
        ["unknown trajectory 'square'", "sine, eight, circle, spline, module:Class"],
    ),
    (
        "an unchecked reference of the wrong shape",
        lambda: SQPSolver(_ocp()).solve(np.zeros(6), np.zeros((6, 5)), check=False),
        DimensionError,
        ["x_ref must have shape (6, 6) for this OCP", "got (6, 5)",
         "pass arrays of the OCP's sizes"],
    ),
    (
        "upper bounds of the wrong shape",
        lambda: _ocp(ub=np.ones(3)),
        DimensionError,
        ["ub must have shape (4,)", "(3,)"],
    ),
    (
        "a vehicle's Q of the wrong size",
        lambda: FalconVehicle(Q=np.eye(5)),
        DimensionError,
        ["Q must have shape (6, 6)", "got (5, 5)"],
    ),
    (
        "an R of the wrong size",
        lambda: _ocp(R=np.eye(3)),
        DimensionError,
        ["R must have shape (4, 4)", "got (3, 3)"],
    ),
    (
        "a negative number of rows",
        lambda: _ocp(n_general=-1),
        InvalidParameterError,
        ["n_general must be an integer >= 0", "got -1"],
    ),
    (
        "a trajectory name that is not a string",
        lambda: trajectory_by_name(3),
        InvalidParameterError,
        ["a trajectory name must be a string", "got int 3", "sine, eight, circle, spline"],
    ),
    (
        "a trajectory class that is not a trajectory",
        lambda: trajectory_by_name("collections:OrderedDict"),
        InvalidParameterError,
        ["collections:OrderedDict must be a PlanarTrajectory", "got OrderedDict"],
    ),
    (
        "a sweep over a horizon of 0",
        lambda: _sweep(
            horizons=(5, 0)),
        InvalidParameterError,
        ["horizon N must be an integer >= 1", "got 0"],
    ),
    (
        "a closed loop of period 0",
        lambda: simulate(step, BacksteppingController(VEHICLE, LAW), REFERENCE, np.zeros(6), 3,
                         0.0, channels=VEHICLE.channels),
        InvalidParameterError,
        ["dt (s) must be a finite number > 0", "got 0.0"],
    ),
    (
        "a closed loop from a matrix of states",
        lambda: simulate(step, BacksteppingController(VEHICLE, LAW), REFERENCE,
                         np.zeros((2, 6)), 3, 0.1, channels=VEHICLE.channels),
        DimensionError,
        ["initial state must have shape (n,)", "got (2, 6)"],
    ),
    (
        "rDMPC's time budget of 0",
        lambda: RDMPC(VEHICLE, REFERENCE, law=LAW, t_max=0.0),
        InvalidParameterError,
        ["t_max (s) must be a finite number > 0", "got 0.0"],
    ),
    (
        "rDMPC's iteration step Delta i_1 of 0",
        lambda: RDMPC(VEHICLE, REFERENCE, law=LAW, delta_i1=0),
        InvalidParameterError,
        ["Delta i_1 must be an integer >= 1", "got 0"],
    ),
    (
        "rDMPC's shortest horizon of 0",
        lambda: RDMPC(VEHICLE, REFERENCE, law=LAW, min_horizon=0),
        InvalidParameterError,
        ["min_horizon must be an integer >= 1", "got 0"],
    ),
    (
        "a terminal weight of the wrong size",
        lambda: _ocp(P=np.eye(5)),
        DimensionError,
        ["P must have shape (6, 6)", "got (5, 5)"],
    ),
    (
        "a vehicle's P of the wrong size",
        lambda: FalconVehicle(P=np.eye(5)),
        DimensionError,
        ["P must have shape (6, 6)", "got (5, 5)"],
    ),
    (
        "a vehicle's thrust limit of 0",
        lambda: FalconVehicle(thrust_limit=0.0),
        InvalidParameterError,
        ["thrust limit (N) must be a finite number > 0", "got 0.0"],
    ),
    (
        "reference inputs of the wrong shape",
        lambda: _solve(u_ref=np.zeros((5, 3))),
        DimensionError,
        ["u_ref must have shape (5, 4)", "got (5, 3)"],
    ),
    (
        "model parameters of the wrong shape",
        lambda: _solve(params=np.zeros((5, 3))),
        DimensionError,
        ["params must have shape (5, 9)", "got (5, 3)"],
    ),
    (
        "row bounds of the wrong length",
        lambda: _solve(n_general=2, G=np.ones((2, 20)), g=np.ones(3)),
        DimensionError,
        ["g must have shape (2,)", "got (3,)"],
    ),
    (
        "row bounds that are a string, unchecked",
        lambda: _solve(n_general=2, G=np.ones((2, 20)), g="ab", check=False),
        DimensionError,
        ["g must be numeric", "got 'ab'"],
    ),
    (
        "row bounds that are a string",
        lambda: _solve(n_general=2, G=np.ones((2, 20)), g="ab"),
        DimensionError,
        ["g must be numeric", "got 'ab'"],
    ),
    (
        "a negative disturbance scale",
        lambda: _cyclic(scale=-1.0),
        InvalidParameterError,
        ["disturbance scale must be a finite number >= 0", "got -1.0"],
    ),
    (
        "a run's time budget of 0",
        lambda: RunConfig(time_budget=0.0),
        InvalidParameterError,
        ["time budget (s) must be a finite number > 0", "got 0.0"],
    ),
    (
        "a run's negative disturbance scale",
        lambda: RunConfig(disturbance_scale=-1.0),
        InvalidParameterError,
        ["disturbance scale must be a finite number >= 0", "got -1.0"],
    ),
    (
        "a sweep's negative disturbance scale",
        lambda: _sweep(disturbance_scales=(0.5, -1.0)),
        InvalidParameterError,
        ["disturbance scale must be a finite number >= 0", "got -1.0"],
    ),
    (
        "a sweep of no seeds",
        lambda: _sweep(seeds=0),
        InvalidParameterError,
        ["seeds must be an integer >= 1", "got 0"],
    ),
    (
        "a sweep's negative position offset",
        lambda: _sweep(position_offset=-1.0),
        InvalidParameterError,
        ["position offset must be a finite number >= 0", "got -1.0"],
    ),
    (
        "a sweep's negative heading offset",
        lambda: _sweep(heading_offset=-1.0),
        InvalidParameterError,
        ["heading offset must be a finite number >= 0", "got -1.0"],
    ),
    (
        "a sweep's negative velocity offset",
        lambda: _sweep(velocity_offset=-1.0),
        InvalidParameterError,
        ["velocity offset must be a finite number >= 0", "got -1.0"],
    ),
    (
        "an unknown QP formulation",
        lambda: SQPSolver(_ocp(), formulation="dense"),
        UnknownNameError,
        ["unknown QP formulation 'dense'", "condensed, sparse, auto"],
    ),
    (
        "an unknown vehicle",
        lambda: RunConfig(vehicle="whale"),
        UnknownNameError,
        ["unknown vehicle 'whale'", "falcon, bluerov2, module:Class"],
    ),
    (
        "an RTI feedback on a state that is a string",
        lambda: _prepared().feedback("ab"),
        DimensionError,
        ["x0 must be numeric", "got 'ab'"],
    ),
    (
        "a yaw inertia that its added inertia cancels",
        lambda: FalconParameters(I_z=2.0, N_rdot=2.0),
        InvalidParameterError,
        ["M_rdot = I_z - added mass must be positive", "got 0.0", "keep N_rdot below I_z"],
    ),
    (
        "a sway inertia that its added mass cancels",
        lambda: FalconParameters(m=100.0, Y_vdot=100.0),
        InvalidParameterError,
        ["M_vdot = m - added mass must be positive", "got 0.0", "keep Y_vdot below m"],
    ),
    (
        "a plant error of -100%",
        lambda: FALCON.with_hydrodynamic_error(-1.0),
        InvalidParameterError,
        ["plant error must be greater than -1", "got -1.0"],
    ),
    (
        "a run's horizon beyond the plausible",
        lambda: RunConfig(horizon=201),
        InvalidParameterError,
        ["horizon N = 201 is implausible", "(20.1 s ahead", "pass N <= 200"],
    ),
]


@pytest.mark.parametrize("what, call, error, fragments", API_CASES, ids=[c[0] for c in API_CASES])
def test_bad_input_raises_a_package_error_that_says_how_to_fix_it(what, call, error, fragments):
    with pytest.raises(error) as exc:
        call()
    assert isinstance(exc.value, SQPMPCError) and isinstance(exc.value, ValueError)
    message = str(exc.value)
    assert "\n" not in message and len(message) <= 300, "messages are one short line"
    for fragment in fragments:
        assert says(message, fragment), f"{fragment!r} missing from {message!r}"


@pytest.mark.parametrize("controller", _controllers(),
                         ids=lambda c: c.name + ("-rti" if getattr(c, "rti", False) else ""))
@pytest.mark.parametrize(
    "t, x, error, fragment",
    [
        (0.0, np.zeros(5), DimensionError, "measured state x must have shape (6,), got (5,)"),
        (0.0, np.array([np.nan, 0, 0, 0, 0, 0]), NonFiniteError, "measured state"),
        (np.inf, np.zeros(6), NonFiniteError, "time t"),
        (0.0, "x", DimensionError, "numeric"),
    ],
)
def test_every_controller_rejects_a_bad_measurement(controller, t, x, error, fragment):
    with pytest.raises(error) as exc:
        controller.command(t, x)
    assert says(str(exc.value), fragment), str(exc.value)


def test_rdmpcs_deadline_may_be_its_whole_budget():
    assert RDMPC(VEHICLE, REFERENCE, law=LAW, deadline_fraction=1.0).deadline_fraction == 1.0


def test_a_runs_plant_error_may_be_anything_above_minus_100_up_to_plus_100_percent():
    for fraction in (-0.999, 0.0, 1.0):  # the ends of (-1, 1]
        assert RunConfig(plant_error=fraction).plant_error == fraction
    with pytest.raises(InvalidParameterError, match="above 100% is implausible"):
        RunConfig(plant_error=1.0 + 1e-9)



def test_an_ocp_keeps_float_weights_and_bounds_in_name_only_warn_of_nothing():
    import warnings

    ocp = _ocp(Q=np.eye(6, dtype=int), R=np.eye(4, dtype=int), P=np.eye(6, dtype=int))
    assert {ocp.Q.dtype, ocp.R.dtype, ocp.P.dtype, ocp.stage_weights.dtype} == {np.dtype(float)}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # ub - lb overflows here: no RuntimeWarning may escape
        solver = SQPSolver(_ocp(lb=-1.7e308, ub=1.7e308))
    np.testing.assert_array_equal(solver.scale, 1.0)  # bounds in name only: unscaled

"""An RTI feedback whose QP has no solution is a failed QP on both paths, never a step."""

import numpy as np
import pytest

from models.falcon import FalconVehicle
from sqpmpc import OCP, SQPSettings, SQPSolver, SQPStatus
from tests.problems import falcon_instance


def _row_ocp(formulation_horizon=5):
    vehicle = FalconVehicle()
    return OCP(vehicle.thrust_dynamics(), formulation_horizon, vehicle.Q,
               vehicle.r_weight * np.eye(4), vehicle.P, -vehicle.thrust_limit,
               vehicle.thrust_limit, n_general=1)


@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
@pytest.mark.parametrize("compiled", [True, False])
def test_an_infeasible_rti_qp_is_a_failed_qp_that_returns_the_prepared_guess(compiled,
                                                                             formulation):
    """The row u_0,1 <= -1000 N lies beyond the bound -500 N: the feedback QP is infeasible.

    Neither path may turn OSQP's (clipped) iterate of such a QP into a command: the step
    is ``qp_failed`` and U is the prepared guess, untouched.
    """
    ocp = _row_ocp()
    _, x0, x_ref = falcon_instance()
    G = np.zeros((1, 20))
    G[0, 0] = 1.0
    g = np.array([-1000.0])  # N: below the thrust limit's -500 N, so no input meets it
    guess = np.full((5, 4), 30.0)
    solver = SQPSolver(ocp, settings=SQPSettings(warn=False), formulation=formulation,
                       compiled=compiled)
    assert solver.compiled is compiled
    solver.prepare(x0, x_ref, G=G, g=g, U0=guess)
    result = solver.feedback(x0 + 0.01)
    assert result.status is SQPStatus.QP_FAILED
    assert not result.status.usable
    assert result.message.startswith("RTI QP failed: ")
    np.testing.assert_array_equal(result.U, guess)
    assert result.sqp_iterations == 1


@pytest.mark.parametrize("compiled", [True, False])
def test_a_feasible_rti_qp_after_an_infeasible_one_is_a_step_again(compiled):
    """The failure is the QP's, not the solver's: the next feasible feedback is usable."""
    ocp = _row_ocp()
    _, x0, x_ref = falcon_instance()
    G = np.zeros((1, 20))
    G[0, 0] = 1.0
    solver = SQPSolver(ocp, settings=SQPSettings(warn=False), compiled=compiled)
    solver.prepare(x0, x_ref, G=G, g=np.array([-1000.0]))
    assert solver.feedback(x0).status is SQPStatus.QP_FAILED
    solver.prepare(x0, x_ref, G=G, g=np.array([400.0]))
    result = solver.feedback(x0)
    assert result.status is SQPStatus.MAX_ITERATIONS
    assert result.message == "real-time iteration: one QP"
    assert result.U[0, 0] <= 400.0 + 1e-3  # the row holds, to OSQP's accuracy

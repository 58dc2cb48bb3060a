"""Native Clarabel and DAQP against native OSQP; every backend on an infeasible QP."""

import numpy as np
import pytest

from models.falcon import FALCON, FalconReference, FalconVehicle, step
from models.trajectories import trajectory_by_name
from sqpmpc.controllers import NMPC
from sqpmpc.errors import BackendError, InvalidParameterError
from sqpmpc.qp import (
    ClarabelBackend,
    DAQPBackend,
    OSQPBackend,
    OSQPSettings,
    QPStatus,
    available_backends,
    make_backend,
    osqp_c,
)


def _first_thrusts(backend, steps=40):
    reference = FalconReference(trajectory_by_name("eight"), FALCON)
    ctrl = NMPC(FalconVehicle(), reference, horizon=5, backend=backend)
    x, out, iterations = np.array([0.5, 0, 0, 0, 0, 0.0]), [], []
    for k in range(steps):
        cmd = ctrl.command(k * 0.1, x)
        assert str(cmd.stats.status) == "ok"
        out.append(cmd.thrusts)
        iterations.append(cmd.stats.qp_iter)
        x = step(x, cmd.tau)
    return np.array(out), iterations


@pytest.mark.parametrize("name, kind", [("clarabel", ClarabelBackend), ("daqp", DAQPBackend)])
def test_native_interior_point_and_active_set_backends_match_native_osqp(name, kind):
    backend = make_backend(name)
    assert isinstance(backend, kind)
    ours, iterations = _first_thrusts(backend)
    osqp, _ = _first_thrusts("osqp")
    np.testing.assert_allclose(ours, osqp, atol=0.05)  # N; OSQP's ADMM tolerance
    assert min(iterations) > 0  # the backend's own count, reported
    assert make_backend(f"qpsolvers:{name}").name == name  # the qpsolvers path stays


def test_clarabel_is_set_up_once_per_structure_and_updated():
    backend = ClarabelBackend()
    _first_thrusts(backend, steps=5)
    assert backend.setups == 1
    for n in (2, 3, 3):  # a new size sets up again, the same size updates
        x = backend.solve(np.eye(n), -np.ones(n), np.zeros(n), np.full(n, 0.5), None, None).x
        np.testing.assert_allclose(x, 0.5, atol=1e-6)
    assert backend.setups == 3


def test_a_kept_clarabel_solver_answers_a_qp_whose_zeros_moved_as_a_fresh_one_does():
    """Same shapes, other zero entries in H and G: Clarabel refuses a new sparsity pattern."""
    kept = ClarabelBackend()
    q, lb, ub, h = np.array([1.0, -1.0, 0.5]), -np.ones(3), np.ones(3), np.array([0.5, 2.0])
    H1, G1 = np.array([[2.0, 0.5, 0.0], [0.5, 1.0, 0.0], [0.0, 0.0, 1.0]]), np.ones((2, 3))
    H2, G2 = np.diag([1.0, 2.0, 3.0]), np.array([[1.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    for H, G in ((H1, G1), (H2, G2), (H1, G2), (H2, G1)):
        ours = kept.solve(H, q, lb, ub, G, h)
        fresh = ClarabelBackend().solve(H, q, lb, ub, G, h)
        assert ours.status is QPStatus.SOLVED
        # an update keeps the set-up's equilibration: the same answer to the solver's accuracy
        np.testing.assert_allclose(ours.x, fresh.x, atol=1e-4)
        np.testing.assert_allclose(ours.y, fresh.y, atol=1e-4)
    assert kept.setups == 1


@pytest.mark.parametrize("name", available_backends())
def test_a_backends_phase_times_start_at_zero_and_only_grow(name):
    backend = make_backend(name)
    assert backend.phase_time == {"update": 0.0, "solve": 0.0}
    before = dict(backend.phase_time)
    for _ in range(2):
        backend.solve(np.eye(2), np.array([1.0, -1.0]), -np.ones(2), np.ones(2), None, None)
        assert all(backend.phase_time[k] >= before[k] for k in before), backend.phase_time
        assert backend.phase_time["solve"] > before["solve"]
        before = dict(backend.phase_time)


@pytest.mark.parametrize("name", [n for n in available_backends() if n.startswith("qpsolvers:")])
def test_a_qpsolvers_backends_message_names_the_solver_and_the_outcome(name):
    backend = make_backend(name)
    solved = backend.solve(np.eye(2), np.array([1.0, -1.0]), -np.ones(2), np.ones(2), None, None)
    assert solved.status is QPStatus.SOLVED and solved.message == f"{backend.solver}: solved"
    unbounded = backend.solve(np.zeros((2, 2)), np.array([-1.0, 0.0]), np.array([-np.inf, -1.0]),
                              np.array([np.inf, 1.0]), None, None)
    # DAQP answers with the stand-in for an infinite bound; the others find no solution
    expected = ("unbounded (a variable reached +-1e+20)" if backend.solver == "daqp"
                else "no solution found")
    assert unbounded.status is QPStatus.FAILED
    assert unbounded.message == f"{backend.solver}: {expected}"
    # a failed solve counts its iterations wherever the solver reports them (not all do)
    assert (unbounded.iterations is None) == (solved.iterations is None), (
        solved.iterations, unbounded.iterations)


@pytest.mark.parametrize("name", available_backends())
def test_an_infeasible_qp_is_never_reported_usable(name):
    """x >= 1 by its bound and x1 + x2 <= 0 by a row: no point meets both."""
    backend = make_backend(name)
    H, q = np.eye(2), np.zeros(2)
    lb, ub = np.ones(2), np.full(2, 10.0)
    G, h = np.ones((1, 2)), np.zeros(1)
    solution = backend.solve(H, q, lb, ub, G, h)
    assert not solution.status.usable, (name, solution.status, solution.x)


def test_osqp_infeasible_iterate_is_not_taken_for_a_solution():
    # osqp returns a finite iterate (near 2e9) on an infeasible QP: the status decides
    solution = OSQPBackend().solve(np.eye(2), np.zeros(2), np.ones(2), np.full(2, 10.0),
                                   np.ones((1, 2)), np.zeros(1))
    assert solution.status.value == "infeasible" and solution.x is None


def _linearized_falcon(horizon=6):
    from sqpmpc.controllers.nmpc import centralized_ocp

    vehicle = FalconVehicle()
    ocp = centralized_ocp(vehicle, horizon)
    reference = FalconReference(trajectory_by_name("eight"), FALCON)
    x0 = np.array([0.3, 0.5, 2.0, 0.1, 0.0, 0.0])
    x_ref = reference.states(np.arange(horizon + 1) * 0.1, x0)
    U = np.random.default_rng(1).uniform(-300, 300, (horizon, 4))
    params = np.zeros((horizon, ocp.dynamics.n_params))
    X, A, B = ocp.dynamics.linearize(x0, U, params)
    return ocp, U, x_ref, params, X, A, B


def test_both_formulations_answer_the_same_qp_through_one_interface():
    """The condensed and the sparse QP give one step, one set of duals and one RTI shift.

    Both on the plain driver, whose QPs pass through one interface (IterationQP).
    """
    from sqpmpc import SQPSettings, SQPSolver

    ocp, U, x_ref, params, X, A, B = _linearized_falcon()
    x0 = X[0]
    tight = OSQPSettings(eps_abs=1e-10, eps_rel=1e-10, max_iter=200000, polishing=True)
    shift = np.array([0.05, -0.02, 0.01, 0.0, 0.02, 0.0])
    answers = []
    for formulation in ("condensed", "sparse"):
        solver = SQPSolver(ocp, OSQPBackend(tight), SQPSettings(max_iter=1, warn=False),
                           formulation, compiled=False)
        solver.prepare(x0, x_ref, U0=U)
        step, shifted = solver.feedback(x0), solver.feedback(x0 + shift)
        one = solver.solve(x0, x_ref, U0=U)
        answers.append((step.U, step.duals, shifted.U, one.kkt, one.cost))
        assert step.timings["qp_solve"] > 0.0
    (x1, y1, s1, r1, J1), (x2, y2, s2, r2, J2) = answers
    np.testing.assert_allclose(x1, x2, atol=500 * 1e-6)  # N
    np.testing.assert_allclose(y1, y2, atol=1e-3 * np.abs(y1).max())
    np.testing.assert_allclose(s1, s2, atol=500 * 1e-6)
    assert np.abs(s1 - x1).max() > 0.5  # N: the shift moved the step
    assert r1 == pytest.approx(r2, rel=1e-3)
    assert J1 == pytest.approx(J2, rel=1e-9)


def test_a_qpsolvers_solver_without_multipliers_gives_no_duals_not_zeros():
    from types import SimpleNamespace

    from sqpmpc.qp.qpsolvers_backend import _duals

    G = np.ones((1, 3))
    assert _duals(SimpleNamespace(z_box=None, z=np.ones(1)), G) is None
    assert _duals(SimpleNamespace(z_box=np.ones(3), z=None), G) is None
    np.testing.assert_array_equal(_duals(SimpleNamespace(z_box=np.ones(3), z=np.full(1, 2.0)), G),
                                  [1.0, 1.0, 1.0, 2.0])
    np.testing.assert_array_equal(_duals(SimpleNamespace(z_box=np.ones(3), z=None), None),
                                  [1.0, 1.0, 1.0])


def test_a_qpsolvers_backend_reports_the_tolerance_it_is_given():
    from sqpmpc.qp import QpsolversBackend

    assert QpsolversBackend("osqp", eps_abs=1e-5).eps == 1e-5
    assert QpsolversBackend("osqp").eps == 1e-7  # the comparable default it sets
    assert QpsolversBackend("quadprog").eps == 1e-9  # none given: the documented default


def test_a_backend_object_without_the_interface_is_refused_with_what_it_lacks():
    class Half:
        name, eps = "half", 1e-6

        def solve(self, *args):
            raise AssertionError("never called")

    with pytest.raises(InvalidParameterError, match="needs phase_time, which Half lacks"):
        make_backend(Half())


@pytest.mark.parametrize("name", available_backends())
def test_an_unbounded_qp_is_never_reported_usable(name):
    """min -x1 with a zero Hessian and no bound on x1: no minimizer exists."""
    backend = make_backend(name)
    H, q = np.zeros((2, 2)), np.array([-1.0, 0.0])
    lb, ub = np.array([-np.inf, -1.0]), np.array([np.inf, 1.0])
    try:
        solution = backend.solve(H, q, lb, ub, None, None)
    except BackendError:  # a solver that needs a definite Hessian may refuse: also safe
        return
    assert not solution.status.usable, (name, solution.status, solution.x)


@pytest.mark.parametrize("name, compiled", [("osqp", True), ("osqp", False)]
                         + [(n, False) for n in ("clarabel", "daqp", "qpsolvers:osqp")
                            if n in available_backends()])
def test_an_infeasible_row_makes_the_sqp_solve_report_qp_failed(name, compiled):
    """The first thrusts must sum to 5000 N, beyond four thrusts of 500 N."""
    from sqpmpc import OCP, SQPSettings, SQPSolver, SQPStatus
    from sqpmpc.controllers.nmpc import centralized_ocp

    base = centralized_ocp(FalconVehicle(), 2)
    ocp = OCP(base.dynamics, 2, base.Q, base.R, base.P, base.lb, base.ub, n_general=1)
    G = np.zeros((1, 8))
    G[0, :4] = -1.0  # -sum(u_0) <= -5000
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    x0 = np.array([0.5, 0, 0, 0, 0, 0.0])
    solver = SQPSolver(ocp, name, SQPSettings(warn=False), compiled=compiled)
    result = solver.solve(x0, reference.states(np.arange(3) * 0.1, x0), G=G,
                          g=np.array([-5000.0]))
    assert result.status is SQPStatus.QP_FAILED and not result.status.usable
    assert result.message.startswith("QP 1 failed: ")  # the QP's own word, then the note
    assert result.message.endswith(" (the initial guess violates G U <= g)")


@pytest.mark.parametrize("status", ["OSQP_NON_CVX", "OSQP_UNSOLVED", "OSQP_SIGINT",
                                    "OSQP_TIME_LIMIT_REACHED", "OSQP_DUAL_INFEASIBLE"])
def test_an_osqp_status_without_a_mapping_is_a_failure(status):
    import osqp

    from sqpmpc.qp.osqp_native import osqp_solution

    solution = osqp_solution(int(osqp.SolverStatus[status]), "its words", 12, np.zeros(2),
                             np.zeros(2))
    assert solution.status is QPStatus.FAILED and solution.x is None
    assert solution.iterations == 12 and solution.message == "its words"


def test_osqps_usable_statuses_are_the_usable_ones_of_its_status_map_on_both_paths():
    import osqp

    from sqpmpc.qp.osqp_native import STATUS_OF_CODE, USABLE_STATUS

    for status in osqp.SolverStatus:
        usable = STATUS_OF_CODE.get(int(status), QPStatus.FAILED).usable
        assert osqp_c.usable_status(int(status)) == usable == (int(status) in USABLE_STATUS)
    assert set(USABLE_STATUS) == {int(osqp.SolverStatus[s]) for s in (
        "OSQP_SOLVED", "OSQP_SOLVED_INACCURATE", "OSQP_MAX_ITER_REACHED")}


@pytest.mark.parametrize("extras, count", [
    ({"iterations": 7}, 7), ({"iter": 4}, 4), ({"iter_count": np.array([2, 3])}, 5),
    ({"info": type("Info", (), {"iter": 9})()}, 9), ({}, None), (None, None)])
def test_a_qpsolvers_solvers_own_iteration_count_is_read_from_where_it_reports_it(extras, count):
    from sqpmpc.qp.qpsolvers_backend import _iterations

    assert _iterations(extras) == count


def test_a_clarabel_exception_is_a_backend_error_that_says_so():
    with pytest.raises(BackendError) as exc:  # q one entry too long: Clarabel's own error
        ClarabelBackend().solve(np.eye(2), np.zeros(3), -np.ones(2), np.ones(2), None, None)
    assert str(exc.value).startswith("Clarabel failed: ") and len(str(exc.value)) > 17


@pytest.mark.parametrize("name", available_backends())
def test_crossed_bounds_or_a_nonconvex_qp_never_get_the_previous_qps_answer(name):
    """osqp's wrapper dropped the exit code of a refused update, and the old QP answered.

    Crossed bounds admit no point at all (one of them beside an infinite bound).
    H = diag(-1, 1) with q = (0, 2) is not convex; a solver may still stop at one of its
    KKT points, all of which have x2 = -1, while the previous QP's answer is (-1, 1).
    """
    good = (np.eye(2), np.array([1.0, -1.0]), -np.ones(2), np.ones(2), None, None)
    crossed = (np.eye(2), np.zeros(2), np.array([1.0, -np.inf]), np.array([-1.0, np.inf]),
               None, None)
    nonconvex = (np.diag([-1.0, 1.0]), np.array([0.0, 2.0]), -np.ones(2), np.ones(2), None,
                 None)
    for bad in (crossed, nonconvex):
        for fresh in (True, False):
            backend = make_backend(name)
            if not fresh:
                assert backend.solve(*good).status.usable  # a workspace holding another QP
            try:
                solution = backend.solve(*bad)
            except BackendError:  # a solver may refuse such data outright: also safe
                solution = None
            if solution is not None and solution.status.usable:
                assert bad is nonconvex and abs(solution.x[1] + 1.0) < 1e-4, (name, solution)
            after = backend.solve(*good)
            assert after.status.usable, (name, after.message)
            np.testing.assert_allclose(after.x, [-1.0, 1.0], atol=1e-4)


def test_osqps_checked_update_keeps_a_matrix_passed_as_none_and_refuses_bad_data():
    import osqp
    import scipy.sparse as sp

    from sqpmpc.qp.osqp_native import update

    solver = osqp.OSQP()
    solver.setup(P=sp.csc_matrix(2.0 * np.eye(2)), q=np.zeros(2), A=sp.csc_matrix(np.eye(2)),
                 l=-np.ones(2), u=np.ones(2), verbose=False)
    assert update(solver, np.array([1.0, -1.0]), -np.ones(2), np.ones(2), None, None) is None
    np.testing.assert_allclose(solver.solve(raise_error=False).x, [-0.5, 0.5], atol=1e-4)
    refused = update(solver, np.zeros(2), -np.ones(2), np.ones(2), np.array([-1.0, -1.0]), None)
    assert refused is not None and refused.status is QPStatus.FAILED
    assert "not quasi-definite" in refused.message
    crossed = update(solver, np.zeros(2), np.ones(2), -np.ones(2), None, None)
    assert crossed is not None and "lower bound above its upper bound" in crossed.message


@pytest.mark.parametrize("name", ["clarabel", "daqp"])
def test_native_backends_give_osqps_multipliers_on_active_lower_upper_and_row_constraints(name):
    """min 1/2 |x|^2 + q x in a box and below a row: x1, x2 and x3 each on another side.

    x1 is at its lower bound, x2 at its upper one, x3 on the row. The multipliers follow
    OSQP's sign: positive on an active upper side.
    """
    H, q, lb, ub, G, h = _box_and_row_qp()
    reference = OSQPBackend(OSQPSettings(eps_abs=1e-10, eps_rel=1e-10, polishing=True)).solve(
        H, q, lb, ub, G, h)
    np.testing.assert_allclose(reference.x, [-1.0, 1.0, 0.5], atol=1e-6)
    np.testing.assert_allclose(reference.y, [-2.0, 2.0, 0.0, 1.5], atol=1e-6)  # H x + q + y = 0
    solution = make_backend(name).solve(H, q, lb, ub, G, h)
    np.testing.assert_allclose(solution.x, reference.x, atol=1e-6)
    np.testing.assert_allclose(solution.y, reference.y, atol=1e-6)


def test_a_usable_osqp_status_with_a_non_finite_iterate_is_a_failure():
    from sqpmpc.qp.osqp_native import osqp_solution

    solved = osqp_solution(1, "solved", 12, np.array([1.0, 2.0]), np.zeros(2))
    assert solved.status is QPStatus.SOLVED and solved.iterations == 12
    broken = osqp_solution(1, "solved", 12, np.array([1.0, np.nan]), np.zeros(2))
    assert broken.status is QPStatus.FAILED and broken.x is None and broken.y is None


def test_osqps_own_errors_and_a_sparse_qp_with_crossed_bounds_never_pass_as_solutions():
    from sqpmpc.sparse import SparseQP, SparseStructure

    with pytest.raises(BackendError, match="OSQP failed: "):  # G one column too wide
        OSQPBackend().solve(np.eye(2), np.zeros(2), -np.ones(2), np.ones(2), np.ones((1, 3)),
                            np.zeros(1))
    from types import SimpleNamespace

    ocp, U, *_ = _linearized_falcon()
    N, nu = U.shape
    W, R = np.ascontiguousarray(ocp.stage_weights), np.ascontiguousarray(ocp.R)
    structure = SparseStructure(N, ocp.nx, nu, 0, W, R, np.full(N * nu, 500.0))
    sparse = SparseQP(structure, OSQPSettings())
    inputs = slice(N * ocp.nx, None)  # the rows below the dynamics rows
    lower, upper = np.zeros(structure.n_rows), np.zeros(structure.n_rows)
    lower[inputs], upper[inputs] = 2.0, 1.0
    qp = SimpleNamespace(q=np.ones(structure.n), lower=lower, upper=upper,
                         A_values=np.ones(structure.to_csc.size))
    crossed = sparse.solve(qp)
    assert crossed.status is QPStatus.FAILED and crossed.x is None
    assert "lower bound above its upper bound" in crossed.message
    lower[inputs] = -1.0
    assert sparse.solve(qp).status.usable  # and it recovers


@pytest.mark.parametrize("name, module", [("clarabel", "clarabel"), ("daqp", "daqp")])
def test_a_native_backend_without_its_solver_or_whose_solver_raises_is_a_backend_error(
        name, module, monkeypatch):
    import sys

    backend = make_backend(name)
    if name == "daqp":  # Clarabel's own error: test_a_clarabel_exception_is_a_backend_error
        def boom(*args, **kwargs):
            raise RuntimeError("boom")

        monkeypatch.setattr(backend._daqp, "solve", boom)
        with pytest.raises(BackendError, match="DAQP failed: boom"):
            backend.solve(np.eye(2), np.zeros(2), -np.ones(2), np.ones(2), None, None)
    monkeypatch.setitem(sys.modules, module, None)  # import raises ImportError
    with pytest.raises(BackendError, match=f"needs {module}: pip install {module}"):
        make_backend(name)


def test_cleaning_up_the_c_solver_is_done_once():
    import scipy.sparse as sp

    ws = osqp_c.CWorkspace(sp.csc_matrix(np.eye(2)), np.zeros(2), sp.csc_matrix(np.eye(2)),
                           -np.ones(2), np.ones(2), OSQPSettings())
    assert ws._finalizer.alive
    ws.close()
    assert not ws._finalizer.alive
    ws.close()  # a second close does nothing


def _box_and_row_qp():
    """min 1/2 |x|^2 + q x in a box and below a row: x1, x2 and x3 each on another side."""
    H, q = np.eye(3), np.array([3.0, -3.0, -2.0])
    return H, q, -np.ones(3), np.ones(3), np.array([[0.0, 0.0, 1.0]]), np.array([0.5])


@pytest.mark.parametrize("name", available_backends())
def test_every_backend_solves_a_qp_with_a_row_and_gives_its_multipliers_or_none(name):
    """x = (-1, 1, 0.5); where a backend gives multipliers, they are OSQP's (H x + q + y = 0)."""
    solution = make_backend(name).solve(*_box_and_row_qp())
    assert solution.status is QPStatus.SOLVED, solution.message
    np.testing.assert_allclose(solution.x, [-1.0, 1.0, 0.5], atol=1e-4)
    if solution.y is not None:
        np.testing.assert_allclose(solution.y, [-2.0, 2.0, 0.0, 1.5], atol=1e-4)


_INFINITE_BOUND_FAILS = {  # found by this test, not fixed yet
    "clarabel": "native Clarabel reports DualInfeasible",
    "piqp": "qpsolvers' piqp finds no solution in 250 iterations"}


@pytest.mark.parametrize("name", [
    pytest.param(name, marks=pytest.mark.xfail(strict=True, reason=_INFINITE_BOUND_FAILS[name]))
    if name in _INFINITE_BOUND_FAILS else name for name in available_backends()])
def test_every_backend_takes_an_infinite_bound_as_no_bound(name):
    """x1 free below and x2 free above reach the unconstrained -3 and 3: no "unbounded" QP."""
    H, q, lb, ub, G, h = _box_and_row_qp()
    lb[0], ub[1] = -np.inf, np.inf
    solution = make_backend(name).solve(H, q, lb, ub, G, h)
    assert solution.status is QPStatus.SOLVED, solution.message
    np.testing.assert_allclose(solution.x, [-3.0, 3.0, 0.5], atol=1e-4)


@pytest.mark.parametrize("scale, answer, fragment", [
    (1.0, [-1.0, 1.0, 0.6], "violates the constraints by"),  # the row: x3 <= 0.5
    (1.0, [-1.0, 1.2, 0.5], "violates the constraints by"),  # the box: x2 <= 1
    (1.0, [-1.0, 1.0, 0.5], "solved"),
    (10.0, [-10.0, 10.0 + 5e-6, 5.0], "solved"),  # 4.5e-7 of 1 + |ub|: within 1e-6
    (10.0, [-10.0 - 5e-6, 10.0, 5.0], "solved"),
    (10.0, [-10.0, 10.0, 5.0 + 5e-6], "solved"),
    (10.0, [-10.0, 10.0 + 5e-5, 5.0], "violates the constraints by"),  # 4.5e-6: beyond
])
def test_a_qpsolvers_answer_beyond_a_row_or_a_bound_is_a_failure(monkeypatch, scale, answer,
                                                                 fragment):
    """The solver says found; its answer is checked against every bound and row.

    A violation counts relative to 1 + |bound|, so the QP is posed at two scales.
    """
    import qpsolvers

    from sqpmpc.qp import qpsolvers_backend

    def found(problem, solver, initvals=None, **options):
        sol = qpsolvers.Solution(problem)
        sol.found, sol.x = True, np.array(answer)
        return sol

    monkeypatch.setattr(qpsolvers, "solve_problem", found)
    H, q, lb, ub, G, h = _box_and_row_qp()
    solution = qpsolvers_backend.QpsolversBackend("osqp").solve(H, q, scale * lb, scale * ub,
                                                                G, scale * h)
    assert solution.status.usable == (fragment == "solved"), solution.message
    assert fragment in solution.message


@pytest.mark.parametrize("lower, upper, P, why", [
    ([1.0, 0.0], [-1.0, 0.0], np.eye(2), "exit flag 1: the data are invalid"),
    ([0.0, 0.0], [1.0, 1.0], np.triu([[1.0, 3.0], [3.0, 1.0]]),
     "exit flag 4: the problem is non-convex"),
])
def test_osqps_c_set_up_refusing_a_qp_says_why(lower, upper, P, why):
    import scipy.sparse as sp

    if osqp_c.c_api()[0] is None:
        pytest.skip(osqp_c.c_api()[1])
    with pytest.raises(BackendError) as exc:
        osqp_c.CWorkspace(sp.csc_matrix(P), np.zeros(2), sp.csc_matrix(np.eye(2)),
                          np.array(lower), np.array(upper), OSQPSettings())
    assert why in str(exc.value) and "check that l <= u" in str(exc.value)


@pytest.mark.parametrize("name", available_backends())
def test_every_backend_solves_a_qp_of_integer_or_fortran_order_arrays_as_its_float_copy(name):
    integral = (2 * np.eye(3, dtype=int), np.array([3, -3, -2]), -np.ones(3, dtype=int),
                np.ones(3, dtype=int), np.array([[0, 1, 1]]), np.array([1]))
    floats = [a.astype(np.float64) for a in integral]
    expected = make_backend(name).solve(*floats)
    as_ints = make_backend(name).solve(*integral)
    fortran = make_backend(name).solve(*(np.asfortranarray(a) for a in floats))
    assert expected.status is as_ints.status is fortran.status is QPStatus.SOLVED
    np.testing.assert_allclose(as_ints.x, expected.x, atol=1e-9)
    np.testing.assert_allclose(fortran.x, expected.x, atol=1e-9)

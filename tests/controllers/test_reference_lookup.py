"""The reference looked up inside the step's compiled call is the Python lookup, bit for bit.

A reference that offers a compiled lookup (:class:`sqpmpc.vehicle.CompiledReference`,
``FalconReference.states_kernel``) has it called by ``NMPC.step`` in the step's one
compiled call; it finds the times on the reference's table and misses any other, which
Python's ``states`` then evaluates (growing the table). The oracle is ``states`` itself:
the kernel is called here through ctypes, apart from the engine, and the controller's
x_ref is compared with ``states`` at every step. A reference of Python only (any object
with ``name``, ``states`` and ``forces``) keeps the Python lookup.
"""

import ctypes
import re

import numpy as np
import pytest

from models.bluerov2 import PoolCircle, PoolSine
from models.falcon import FALCON, FalconReference, FalconVehicle, step
from models.trajectories import trajectory_by_name
from sqpmpc import SQPSolver
from sqpmpc.controllers import NMPC
from sqpmpc.controllers.nmpc import controller_settings
from sqpmpc.errors import DimensionError, InvalidParameterError
from sqpmpc.vehicle import (
    REFERENCE_FOUND,
    REFERENCE_MISSED,
    CompiledReference,
    ReferenceKernel,
)

DURATION = 5.0  # s: the reference's own span; the times below reach 80 times beyond it
N_TIMES, DT = 6, 0.1  # N + 1 times of a horizon of 5, the sampling period (s)
_SIGNATURE = ctypes.CFUNCTYPE(ctypes.c_int32, ctypes.c_int64, ctypes.c_int64, ctypes.c_void_p,
                              ctypes.c_double, ctypes.c_double, ctypes.c_void_p,
                              ctypes.c_void_p)


def _trajectories():
    """Every trajectory in models/: the named ones, the spline, the BlueROV2's two."""
    return [trajectory_by_name(name) for name in ("sine", "eight", "circle", "spline")] + [
        PoolSine(), PoolCircle()]


def _kernel(lookup: ReferenceKernel, t0: float, x_now: np.ndarray):
    """The compiled lookup called by its address: ``(code, x_ref)``."""
    out = np.full((N_TIMES, 6), np.nan)
    code = _SIGNATURE(lookup.states_into)(N_TIMES, 6, lookup.data.ctypes.data, t0, DT,
                                          x_now.ctypes.data, out.ctypes.data)
    return code, out


def _times(t0: float) -> np.ndarray:
    return t0 + np.arange(N_TIMES) * DT  # as NMPC forms them


#: (t0, on the grid): the start, inside the first table, at its end, far beyond it, and
#: off the grid by less and more than the grid's 1e-9 s tolerance
STARTS = [(0.0, True), (0.1 * 7, True), (0.1 * 509, True), (0.1 * 3000, True),
          (0.1 * 4000 + 0.05, False), (12.34, False), (0.1 * 40 + 1e-6, False),
          (0.1 * 40 + 1e-12, True)]


@pytest.mark.parametrize("trajectory", _trajectories(), ids=lambda tr: tr.name)
def test_the_compiled_lookup_is_states_bit_for_bit_or_it_misses(trajectory):
    reference = FalconReference(trajectory, FALCON, duration=DURATION)
    headings = FalconReference(trajectory, FALCON, duration=DURATION)  # grows no table of it
    assert isinstance(reference, CompiledReference)
    found, first_missed = 0, []
    for t0, on_grid in STARTS:
        psi_0 = headings.augment(_times(t0))["x_d"][0, 2]
        for turns in (-3, -1, 0, 1, 2):
            for offset in (0.0, 3.0, -3.1, np.pi, -np.pi):  # pi: a tie, rounded to even
                x_now = np.zeros(6)
                x_now[2] = psi_0 + 2 * np.pi * turns + offset
                code, out = _kernel(reference.states_kernel(), t0, x_now)
                if code == REFERENCE_MISSED:
                    first_missed.append(t0)
                    reference.states(_times(t0), x_now)  # Python's lookup grows the table
                    code, out = _kernel(reference.states_kernel(), t0, x_now)
                assert code == (REFERENCE_FOUND if on_grid else REFERENCE_MISSED), (t0, code)
                if code == REFERENCE_FOUND:
                    found += 1
                    np.testing.assert_array_equal(out, reference.states(_times(t0), x_now))
    assert found == 25 * sum(on for _, on in STARTS)
    # on the grid, a miss is a time beyond the table: before the first table of 512 rows
    # (51.2 s), past its end, and far beyond the grown one
    assert sorted({t for t in first_missed if dict(STARTS)[t]}) == [0.0, 0.1 * 509, 0.1 * 3000]


def test_data_the_reference_replaced_miss_from_then_on():
    """A table grown by any caller: a controller holding the old data asks Python again."""
    reference = FalconReference(trajectory_by_name("circle"), FALCON, duration=DURATION)
    reference.states(_times(1.0))
    old = reference.states_kernel()
    x_now = np.zeros(6)
    assert _kernel(old, 1.0, x_now)[0] == REFERENCE_FOUND
    reference.states(np.array([500.0]))  # beyond the table: a new one
    new = reference.states_kernel()
    assert new.data is not old.data
    assert _kernel(old, 1.0, x_now)[0] == REFERENCE_MISSED
    code, out = _kernel(new, 1.0, x_now)
    assert code == REFERENCE_FOUND
    np.testing.assert_array_equal(out, reference.states(_times(1.0), x_now))


class PythonReference:
    """A user's own reference: ``name``, ``states`` and ``forces`` only, every call counted."""

    def __init__(self, inner) -> None:
        self.inner, self.name, self.calls = inner, inner.name, 0

    def states(self, t, x_now=None):
        self.calls += 1
        return self.inner.states(t, x_now)

    def forces(self, t):
        return self.inner.forces(t)


class _Counted:
    """Counts the Python lookups of a compiled reference (its ``states`` on the instance)."""

    def __init__(self, reference) -> None:
        self.calls, states = 0, reference.states

        def counted(t, x_now=None):
            self.calls += 1
            return states(t, x_now)

        reference.states = counted


def _schedule():
    """Step times: on the grid, a jump far beyond the table, off the grid, on it again."""
    on = [k * 0.1 for k in range(40)]
    beyond = [300.0 + k * 0.1 for k in range(20)]
    off = [310.0 + k * 0.1 + 0.03 for k in range(10)]
    return on + beyond + off + [320.0 + k * 0.1 for k in range(20)]


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("case", ["sine", "eight"])
def test_a_step_applies_what_the_python_lookup_gives_bit_for_bit(compiled, case):
    """The compiled lookup's controller against a user's reference's: same x_ref, same out."""
    vehicle = FalconVehicle()
    looked_up = FalconReference(trajectory_by_name(case), FALCON, duration=DURATION)
    own = PythonReference(FalconReference(trajectory_by_name(case), FALCON, duration=DURATION))
    assert not isinstance(own, CompiledReference)
    by_kernel = NMPC(vehicle, looked_up, horizon=5, compiled=compiled)
    by_python = NMPC(vehicle, own, horizon=5, compiled=compiled)
    counted = _Counted(looked_up)
    x = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    out_kernel, out_python = np.empty(7), np.empty(7)
    misses = []
    for k, t in enumerate(_schedule()):
        if k == 45:  # another caller grows both tables: the lookup's data are replaced
            looked_up.states(np.array([900.0]))
            own.inner.states(np.array([900.0]))
        before = counted.calls
        status = by_kernel.step(t, x, out_kernel)
        assert by_python.step(t, x, out_python) == status
        np.testing.assert_array_equal(out_kernel, out_python)
        np.testing.assert_array_equal(by_kernel.solver._arrays.x_ref,
                                      looked_up.states(t + np.arange(6) * 0.1, x))
        misses.append(counted.calls - before - 1)  # less the oracle's own call just above
        x = step(x, out_kernel[4:])
    assert own.calls == len(misses)  # every step of the user's reference in Python
    # Python looked up where the lookup had no entry: the jump beyond the table, the step
    # after the other caller's growth, every off-grid step (the first step's guess, tau_d,
    # grew the first table, and the controller took its new data before the step)
    assert [k for k, m in enumerate(misses) if m] == [40, 45, *range(60, 70)]


def test_a_controller_reset_keeps_its_reference_lookup():
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON, duration=DURATION)
    nmpc = NMPC(vehicle, reference, horizon=5)
    x, out, first = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0]), np.empty(7), np.empty(7)
    nmpc.step(0.0, x, first)
    nmpc.step(0.1, x, out)
    nmpc.reset()
    counted = _Counted(reference)
    nmpc.step(0.0, x, out)
    np.testing.assert_array_equal(out, first)
    nmpc.step(0.1, x, out)
    assert counted.calls == 0


def _attached_solver():
    nmpc = NMPC(FalconVehicle(), PythonReference(
        FalconReference(trajectory_by_name("sine"), FALCON, duration=DURATION)), horizon=5)
    solver = SQPSolver(nmpc.ocp, "osqp", controller_settings(None))
    solver.attach_command(500.0, nmpc.safe.command_map)
    return solver


def test_a_step_at_a_time_needs_an_attached_reference():
    solver = _attached_solver()
    with pytest.raises(InvalidParameterError, match="call attach_reference"):
        solver.step_at(np.zeros(6), 0.0, np.zeros((5, 4)))


@pytest.mark.parametrize("t", [float("nan"), "0.1", 1])
def test_a_step_at_a_time_that_is_no_finite_float_is_refused(t):
    solver = _attached_solver()
    reference = FalconReference(trajectory_by_name("sine"), FALCON, duration=DURATION)
    solver.attach_reference(reference.states_kernel(), DT)
    with pytest.raises(InvalidParameterError, match="expected a finite float"):
        solver.step_at(np.zeros(6), t, np.zeros((5, 4)))


def test_attach_reference_refuses_what_is_no_lookup():
    reference = FalconReference(trajectory_by_name("sine"), FALCON, duration=DURATION)
    lookup = reference.states_kernel()
    bare = SQPSolver(NMPC(FalconVehicle(), reference, horizon=5).ocp, "osqp")
    with pytest.raises(InvalidParameterError, match="call attach_command"):
        bare.attach_reference(lookup, 0.1)
    solver = _attached_solver()
    with pytest.raises(InvalidParameterError, match=re.escape("pass reference.states_kernel()")):
        solver.attach_reference(reference, 0.1)
    with pytest.raises(DimensionError, match="contiguous 1-d float64"):
        solver.attach_reference(ReferenceKernel(lookup.states_into, lookup.data[::2]), 0.1)
    with pytest.raises(InvalidParameterError, match="dt"):
        solver.attach_reference(lookup, -0.1)


def test_a_time_of_another_number_type_is_looked_up_as_its_float():
    """``measurement`` makes t a float; an int or numpy time must not pass for an x_ref."""
    vehicle, x = FalconVehicle(), np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    looked_up = FalconReference(trajectory_by_name("sine"), FALCON, duration=DURATION)
    own = PythonReference(FalconReference(trajectory_by_name("sine"), FALCON,
                                          duration=DURATION))
    by_kernel, by_python = NMPC(vehicle, looked_up, horizon=5), NMPC(vehicle, own, horizon=5)
    counted = _Counted(looked_up)
    out_kernel, out_python = np.empty(7), np.empty(7)
    for t in (0, np.float64(0.1), np.float32(0.5), 3):  # 0.5: on the grid in float32 too
        by_kernel.step(t, x, out_kernel)
        by_python.step(float(t), x, out_python)
        np.testing.assert_array_equal(out_kernel, out_python)
    assert counted.calls == 0


class _Shifted(FalconReference):
    """A subclass with its own states: x_d 1 m further east (the kernel knows nothing of it)."""

    def states(self, times, x_now=None):
        x_d = super().states(times, x_now).copy()
        x_d[:, 0] += 1.0
        return x_d


def _after_one_step(compiled):
    """``(nmpc, x, out)``: an NMPC on Case I's sine after its first step at t = 0."""
    reference = FalconReference(trajectory_by_name("sine"), FALCON, duration=DURATION)
    nmpc = NMPC(FalconVehicle(), reference, horizon=5, compiled=compiled)
    x, out = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0]), np.empty(7)
    nmpc.step(0.0, x, out)
    return nmpc, x, out


@pytest.mark.parametrize("compiled", [True, False])
def test_a_reference_assigned_later_or_overriding_states_is_the_one_looked_up(compiled):
    """The step's x_ref is ``controller.reference.states``'s, whatever replaced it."""
    nmpc, x, out = _after_one_step(compiled)
    times = 0.1 + np.arange(6) * 0.1
    for reference in (FalconReference(trajectory_by_name("circle"), FALCON, duration=DURATION),
                      PythonReference(FalconReference(trajectory_by_name("eight"), FALCON,
                                                      duration=DURATION)),
                      _Shifted(trajectory_by_name("sine"), FALCON, duration=DURATION)):
        nmpc.reference = reference
        nmpc.step(0.1, x, out)
        np.testing.assert_array_equal(nmpc.solver._arrays.x_ref, reference.states(times, x))
    assert _Shifted(trajectory_by_name("sine"), FALCON).states_kernel() is None


@pytest.mark.parametrize("compiled", [True, False])
def test_a_lookup_that_misses_solves_and_settles_nothing(compiled):
    """``step_at`` beyond the table leaves the plan, the command and the outcome as they were."""
    nmpc, x, _ = _after_one_step(compiled)
    solver = nmpc.solver
    solver._arrays.U[...] += 1.0  # an iterate no step solved: settling on it would show
    before = (solver.command.copy(), solver.previous_plan.copy(), solver.step_outcome(),
              solver._arrays.U.copy(), solver.has_previous)
    solver.step_at(x, 900.0, None)  # far beyond the table: a miss
    assert solver.reference_missed
    after = (solver.command, solver.previous_plan, solver.step_outcome(), solver._arrays.U,
             solver.has_previous)
    for was, now in zip(before, after, strict=True):
        np.testing.assert_array_equal(now, was)
    assert not solver._flags["active"][0] and not solver._flags["look_up"][0]

"""The clocks of sqpmpc.clock: what a cost clock charges, and what make_clock accepts."""

import dataclasses

import pytest

from sqpmpc import clock as clocks
from sqpmpc.clock import CLOCKS, CostClock, CostModel, WallClock, make_clock
from sqpmpc.errors import InvalidParameterError, UnknownNameError


def test_a_solve_costs_its_fixed_part_and_its_iterations_per_decision_variable():
    model = CostModel(step_s=7.0, solve_s=3.0, sqp_iteration_s=0.5, qp_iteration_s=0.25)
    # 3 + n (0.5 i_sqp + 0.25 i_qp) s
    assert model.solve_cost(4, 2, 10) == 3.0 + 4 * (0.5 * 2 + 0.25 * 10)
    assert model.solve_cost(1, 0, 0) == 3.0
    assert model.solve_cost(20, 3, 0) == 3.0 + 20 * 1.5


def test_the_default_cost_model_is_the_one_docs_distributed_md_states():
    assert dataclasses.asdict(CostModel()) == {"step_s": 60e-6, "solve_s": 25e-6,
                                               "sqp_iteration_s": 0.6e-6,
                                               "qp_iteration_s": 0.02e-6}


@pytest.mark.parametrize("field", ["step_s", "solve_s", "sqp_iteration_s", "qp_iteration_s"])
@pytest.mark.parametrize("value", [-1e-6, float("inf"), float("nan")])
def test_a_cost_model_refuses_a_negative_or_non_finite_charge(field, value):
    with pytest.raises(InvalidParameterError, match=f"cost model {field}"):
        CostModel(**{field: value})
    assert getattr(CostModel(**{field: 0.0}), field) == 0.0  # zero is a free operation


def test_a_cost_clock_reads_the_sum_of_its_charges_and_restarts_from_zero():
    c = CostClock(CostModel(step_s=1.0))
    assert (c.name, c.repeatable, c.model.step_s) == ("cost", True, 1.0)
    assert c.now() == 0.0
    c.charge(0.25)
    c.charge(0.5)
    assert c.now() == 0.75 and c.now() == 0.75  # reading it costs nothing
    c.reset()
    assert c.now() == 0.0
    assert isinstance(CostClock().model, CostModel)  # the default model


def test_the_wall_clock_is_perf_counter_and_ignores_charges(monkeypatch):
    readings = iter([10.0, 12.5])
    monkeypatch.setattr(clocks.time, "perf_counter", lambda: next(readings))
    w = WallClock()
    assert (w.name, w.repeatable, w.model) == ("wall", False, None)
    assert w.now() == 10.0
    w.charge(100.0)
    w.reset()
    assert w.now() == 12.5  # neither the charge nor the reset moved it


def test_a_clock_by_name_or_as_an_object():
    assert CLOCKS == ("cost", "wall")
    assert isinstance(make_clock("cost"), CostClock) and isinstance(make_clock("wall"), WallClock)
    assert make_clock("cost") is not make_clock("cost")  # a fresh one each time
    mine = CostClock()
    assert make_clock(mine) is mine
    with pytest.raises(UnknownNameError, match="unknown clock 'sundial'; expected one of: "
                                               "cost, wall"):
        make_clock("sundial")


def test_an_object_that_is_not_a_clock_is_refused_with_what_it_lacks():
    class Half:
        name, repeatable, model = "half", True, None

        def now(self):
            return 0.0

    with pytest.raises(InvalidParameterError, match=r"a clock needs charge, reset, which Half "
                                                    r"lacks"):
        make_clock(Half())

"""Statuses are types: a step's outcome and reason, an SQP solve's status; never strings."""

import os
import pathlib
import re

import pytest

from sqpmpc.controllers.status import (
    OK,
    RELAXED,
    Fallback,
    Outcome,
    StepStatus,
    fallback,
)
from sqpmpc.errors import InvalidParameterError
from sqpmpc.sqp import SQPStatus

ENGINE = pathlib.Path(__file__).resolve().parents[2] / "sqpmpc"


@pytest.mark.parametrize("status", [OK, RELAXED, *(fallback(r) for r in Fallback)])
def test_a_status_written_to_a_file_reads_back_as_itself(status):
    text = str(status)
    assert StepStatus.parse(text) == status
    assert text.startswith("fallback:") == status.fell_back


def test_the_file_text_is_the_one_result_files_have_always_used():
    assert [str(OK), str(RELAXED), str(fallback(Fallback.TIME_BUDGET))] == [
        "ok", "relaxed", "fallback:time_budget"]


def test_a_fallback_needs_a_reason_and_nothing_else_has_one():
    with pytest.raises(InvalidParameterError, match="a fallback needs a reason"):
        StepStatus(Outcome.FALLBACK)
    with pytest.raises(InvalidParameterError, match="only a fallback has one"):
        StepStatus(Outcome.OK, Fallback.CLIPPED)
    with pytest.raises(InvalidParameterError, match="unknown step status 'fallback:late'"):
        StepStatus.parse("fallback:late")


def test_an_unusable_solve_falls_back_for_its_own_reason():
    assert Fallback.of(SQPStatus.QP_FAILED) is Fallback.QP_FAILED
    assert Fallback.of(SQPStatus.NUMERICAL_ERROR) is Fallback.NUMERICAL_ERROR
    # a usable status whose solution is not finite is a numerical error, not "converged"
    assert Fallback.of(SQPStatus.CONVERGED) is Fallback.NUMERICAL_ERROR


def test_a_deadline_stop_is_an_sqp_status_whose_iterate_is_usable():
    assert SQPStatus.DEADLINE.usable and not SQPStatus.DEADLINE.converged


@pytest.mark.skipif("MUTANT_UNDER_TEST" in os.environ,
                    reason="mutmut's copy of sqpmpc/ holds the text of every mutant")
def test_the_engine_never_decides_on_the_text_of_a_status_or_a_message():
    """No ``startswith("fallback``, no matching on messages or status values, in sqpmpc/."""
    pattern = re.compile(r"""startswith\(\s*["'](fallback|stopped|KKT|step|QP)|"""
                         r"""message\s*(==|!=|\.startswith|\.endswith)|"""
                         r"""\bin\s+\w*\.?message\b|status\.value\s*(==|!=|in)""")
    hits = [f"{path.relative_to(ENGINE.parent)}:{k}: {line.strip()}"
            for path in ENGINE.rglob("*.py")
            for k, line in enumerate(path.read_text().splitlines(), 1) if pattern.search(line)]
    assert not hits, "\n".join(hits)

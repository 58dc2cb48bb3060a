"""A closed-loop step's decisions in compiled code: the warm start, the refusal, the safe command.

One copy of each, called from everywhere (inlined into their callers' compiled code,
which spares a compilation of each):

- :func:`shift_into`: the shifted previous solution of (16), the next warm start;
- :func:`refusal`: whether a solution's first thrusts may be applied, and if not why;
- :func:`settle`: what a step applies: its solution, else the shifted previous one if
  that is valid, else (``needs_law``) the auxiliary law, which Python evaluates;
- :func:`safe_values`: the command's excess beyond its limits, its clipping and its
  allocation tau = B u (5).

The centralized controller's compiled step runs them inside the SQP solve's one compiled
call (:func:`sqpmpc.kernel.begin` and, after the loop, :func:`sqpmpc.kernel.end_step`,
when the workspace's ``closed_loop`` record is active); the plain driver, the RTI path
and a backend error settle through :func:`sqpmpc.kernel.settle_entry`, and
:class:`sqpmpc.controllers.base.SafeCommand` calls the ``*_entry`` functions here for
every controller. The statuses these codes become are Python's
(:mod:`sqpmpc.controllers.status`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Why a step did not apply its solution: it did (APPLIED); its SQP status is not usable;
#: it is not finite (the whole plan: it is the next warm start); its first thrusts lie
#: beyond the limit; the QP backend raised (set from Python, plain path only).
APPLIED, UNUSABLE_STATUS, NOT_FINITE, BEYOND_LIMIT, BACKEND_RAISED = range(5)
#: Rounding allowed beyond the thrust limit, relative to it.
LIMIT_RTOL = 1e-9
#: The closed-loop record of a workspace (``closed_loop``): one step's flags and outcome.
CLOSED_LOOP = np.dtype([
    ("active", np.bool_),  # the solve is a controller's step: the hooks run
    ("has_previous", np.bool_),  # ``previous`` holds the last applied plan
    ("limit", np.float64),  # the thrust limit (N)
    ("refusal", np.int64),  # APPLIED, or why not
    ("has_computed", np.bool_),  # ``computed`` holds the solve's first thrusts
    ("needs_law", np.bool_),  # neither plan could be applied: the auxiliary law
    ("excess", np.float64),  # how far the command lay beyond its limits before clipping
    ("look_up", np.bool_),  # the step looks x_ref up (the workspace's reference kernel)
    ("missed", np.bool_),  # that lookup had no entry: nothing was solved
    ("t", np.float64),  # the step's time (s), the first of the reference's times
    ("dt", np.float64),  # the spacing of the reference's times (s)
])


@njit(cache=True, nogil=True, inline="always")
def shift_into(out, U):
    """``out`` = [u(1), ..., u(N-1), u(N-1)] of ``U`` (N, n), the shifted solution of (16)."""
    N = U.shape[0]
    for k in range(N):
        source = min(k + 1, N - 1)
        for i in range(U.shape[1]):
            out[k, i] = U[source, i]


@njit(cache=True, nogil=True, inline="always")
def valid(thrusts, limit):
    """Finite, and every thrust within the limit up to rounding (NaN compares False)."""
    bound = limit * (1.0 + LIMIT_RTOL)
    for v in thrusts.ravel():
        if not abs(v) <= bound:
            return False
    return True


@njit(cache=True, nogil=True, inline="always")
def _finite(values):
    for v in values.ravel():
        if not np.isfinite(v):
            return False
    return True


@njit(cache=True, nogil=True, inline="always")
def _copy(dst, src):
    """``dst[...] = src`` for two arrays of one size (a loop: no shape-check code to compile)."""
    d, s = dst.ravel(), src.ravel()
    for i in range(d.size):
        d[i] = s[i]


@njit(cache=True, nogil=True, inline="always")
def refusal(usable, U, limit):
    """APPLIED if a solution ``U`` of a solve whose status is ``usable`` may be applied."""
    if not usable:
        return UNUSABLE_STATUS
    if not _finite(U):
        return NOT_FINITE
    return APPLIED if valid(U[0], limit) else BEYOND_LIMIT


@njit(cache=True, nogil=True, inline="always")
def settle(cl, reason, U, guess, previous, chosen, computed):
    """Apply ``U`` if ``reason`` is APPLIED; else the shifted previous plan ``guess``, if valid.

    Writes the thrusts to apply into ``chosen`` unless ``cl.needs_law``, and the solve's
    first thrusts into ``computed`` (but for a backend error, which gave none).
    """
    cl.refusal, cl.needs_law = reason, False
    cl.has_computed = reason != BACKEND_RAISED
    if cl.has_computed:
        _copy(computed, U[0])
    if reason == APPLIED:
        _copy(previous, U)
        cl.has_previous = True
        _copy(chosen, U[0])
    elif cl.has_previous and valid(guess[0], cl.limit):
        _copy(previous, guess)
        _copy(chosen, guess[0])
    else:
        cl.has_previous, cl.needs_law = False, True


@njit(cache=True, nogil=True, inline="always")
def _max_abs(values):
    """max |v|, NaN if any entry is NaN (as numpy's max)."""
    m = -np.inf
    for v in values.ravel():
        a = abs(v)
        if a != a:
            return np.nan
        if a > m:
            m = a
    return m


@njit(cache=True, nogil=True, inline="always")
def _larger(a, b):
    """Python's ``max(a, b)``: ``b`` only if it compares greater (NaN ``a`` stays)."""
    return b if b > a else a


@njit(cache=True, nogil=True, inline="always")
def clip_into(out, thrusts, limit):
    """``out`` = ``thrusts`` clipped to +-limit (NaN stays NaN)."""
    o, u = out.ravel(), thrusts.ravel()
    for i in range(u.size):
        v = u[i]
        if v < -limit:
            v = -limit
        if v > limit:
            v = limit
        o[i] = v


@njit(cache=True, nogil=True, inline="always")
def safe_values(thrusts, computed, has_computed, forces, force_limit, limit, B, clipped, tau):
    """The excess of a command before clipping; ``clipped`` and ``tau = B clipped`` written.

    The excess is the largest of ``thrusts`` beyond ``limit``, ``computed`` (if
    ``has_computed`` and finite: NaN failed, it is not big) beyond it and ``forces`` (if
    any) beyond ``force_limit``; zero if none exceeds, inf if it is not finite.
    """
    excess = _max_abs(thrusts) - limit
    if has_computed and _finite(computed):
        excess = _larger(excess, _max_abs(computed) - limit)
    if forces.size:
        excess = _larger(excess, _max_abs(forces) - force_limit)
    excess = _larger(excess, 0.0) if np.isfinite(excess) else np.inf
    clip_into(clipped, thrusts, limit)
    for i in range(tau.size):
        total = 0.0
        for j in range(clipped.size):
            total += B[i, j] * clipped[j]
        tau[i] = total
    return excess


# -- entry points for Python callers -----------------------------------------------------------
@njit(cache=True, nogil=True)
def shift_entry(out, U):
    """:func:`shift_into`, for Python callers."""
    shift_into(out, U)


@njit(cache=True, nogil=True)
def refusal_entry(usable, U, limit):
    """:func:`refusal`, for Python callers."""
    return refusal(usable, U, limit)


@njit(cache=True, nogil=True)
def valid_entry(thrusts, limit):
    """:func:`valid`, for Python callers."""
    return valid(thrusts, limit)


@njit(cache=True, nogil=True)
def clip_entry(out, thrusts, limit):
    """:func:`clip_into`, for Python callers."""
    clip_into(out, thrusts, limit)


@njit(cache=True, nogil=True)
def safe_values_entry(thrusts, computed, has_computed, forces, force_limit, limit, B, clipped,
                      tau):
    """:func:`safe_values`, for Python callers."""
    return safe_values(thrusts, computed, has_computed, forces, force_limit, limit, B,
                       clipped, tau)

"""``sqpmpc bench``: measurements, not tests.

The engine against its peers on the identical OCP, horizon scaling, QP backends, the
distributed controllers against the centralized one, where the time goes, engine
variants, interior-point iterations against (9), the cold start, acados and the
coordination schemes' gap to the centralized optimum: one module per item, ``item1_peers``
to ``item10_coordination``, in the order they run and are reported.
:func:`run_benchmarks` writes ``DIR/bench.json``, ``DIR/bench.md`` and the plots.

Nothing is imported here until asked for, so that the cold start's child process
(:mod:`.cold_start_child`) times its own imports.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .config import BenchConfig
    from .suite import run_benchmarks
    from .summary import BenchReport

__all__ = ["BenchConfig", "BenchReport", "run_benchmarks"]


def __getattr__(name: str) -> Any:
    if name == "BenchConfig":
        from .config import BenchConfig

        return BenchConfig
    if name == "BenchReport":
        from .summary import BenchReport

        return BenchReport
    if name == "run_benchmarks":
        from .suite import run_benchmarks

        return run_benchmarks
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

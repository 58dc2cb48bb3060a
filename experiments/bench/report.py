"""bench.md: every item's rows as markdown tables. The only place display names are made."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .. import coordination as coordination_study
from .item1_peers import PeerCase, Solver
from .item2_scaling import Scaling, Series
from .item3_backends import BackendRow
from .item4_distributed import Controller, DistributedRow
from .item5_profile import Phase, Profile
from .item6_variants import HessianRow, Variant, VariantRow
from .item7_interior_point import InteriorPoint
from .item8_cold_start import Cache, ColdStart
from .item9_acados import AcadosItem
from .loop import SolverRun
from .stats import Spread

if TYPE_CHECKING:
    from .summary import BenchReport

SOLVERS = {Solver.ENGINE: "engine (native OSQP)", Solver.ENGINE_RTI: "engine RTI",
           Solver.IPOPT: "CasADi + IPOPT", Solver.SQPMETHOD: "CasADi sqpmethod + OSQP"}
PHASES = {
    Phase.QP_UPDATE: "QP update (OSQP's timer: scaling, refactorization)",
    Phase.QP_SOLVE: "QP solve (OSQP's timer: ADMM)",
    Phase.QP_HANDOVER: "QP hand-over (the QP's data to the solver, its answer back)",
    Phase.ENGINE: "engine (model, condensing, decisions, line search, the drivers' Python)",
    Phase.CONTROLLER: "controller (reference, warm start, assumed trajectories, contraction)",
}
CACHES = {Cache.EMPTY: "first-ever compile (empty numba cache)", Cache.WARM: "cache load"}
#: shown for a count the solver does not report (never 0)
NOT_REPORTED = "not reported"


def num(value: float | None, digits: int = 4) -> str:
    """``value`` to ``digits`` significant digits, whole above them; '' for None or NaN."""
    if value is None or not math.isfinite(value):
        return ""
    if value != 0 and abs(value) >= 10**digits:
        return f"{value:.0f}"
    return f"{value:.{digits}g}"


def flops(value: float) -> str:
    """A flop count to three significant digits."""
    return f"{value:.3g}"


def median(spread: Spread | None) -> str:
    """A spread's median, or 'not reported'."""
    return NOT_REPORTED if spread is None else num(spread.median)


def table(header: list[str], rows: list[list[str]]) -> list[str]:
    """A markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(row) + " |" for row in rows]


def markdown(r: BenchReport) -> str:
    """The whole report."""
    lines = header(r)
    for section in (peers(r.peers), scaling(r.scaling), backends(r.backends),
                    distributed(r.distributed), profile(r.profile), variants(r.variants),
                    hessians(r.mdmpc_hessians), interior_point(r.interior_point),
                    cold_start(r.cold_start), acados(r.acados), coordination(r.coordination)):
        lines += ["", *section]
    return "\n".join(lines) + "\n"


def header(r: BenchReport) -> list[str]:
    """The title, the machine and the settings."""
    m, c = r.machine, r.config
    versions = ", ".join(f"{k} {v}" for k, v in m.versions.items())
    clock = ("" if c.repeatable else " rDMPC on the wall clock: its rows differ from run to "
             "run beyond the timings.")
    return ["# sqpmpc benchmarks", "",
            f"Machine: {m.cpu}, {m.cores} cores; Python {m.python}, {versions}."
            f"{' Quick run.' if c.quick else ''} mDMPC and rDMPC with the {c.contraction}"
            f" contraction, rDMPC on the {c.clock} clock.{clock}", "",
            "Every figure over the steps of a run is its median (IQR or p95 where shown). "
            "Each solver has solved once, untimed, before its timed steps: no timed step "
            "includes a compile or a cache load."]


def _solver_cells(run: SolverRun) -> list[str]:
    t = run.wall_ms
    return [num(t.median), num(t.iqr), num(t.p95), median(run.sqp_iter), median(run.qp_iter),
            f"{run.position_rmse_m:.6f}", str(run.failures), f"{run.max_abs_thrust_N:.1f}"]


def peers(cases: list[PeerCase]) -> list[str]:
    """Item 1."""
    rows = [[f"{c.trajectory} N={c.N}", SOLVERS[s], *_solver_cells(run)]
            for c in cases for s, run in c.runs.items()]
    ratios = [[f"{c.trajectory} N={c.N}", num(c.wall_ratio_engine_to_ipopt, 3),
               num(c.wall_ratio_engine_rti_to_ipopt, 3), num(c.max_first_thrust_gap_to_ipopt_N, 3)]
              for c in cases if c.wall_ratio_engine_to_ipopt is not None]
    lines = ["## Peers on the identical OCP (thrust space, Euler, warm start from the shifted "
             "solution)", "", "NLP it/step: SQP iterations, or IPOPT's interior-point "
             "iterations.", "",
             *table(["case", "solver", "median ms", "IQR ms", "p95 ms", "NLP it/step",
                     "QP it/step", "RMSE (m)", "failures", "max thrust (N)"], rows)]
    if ratios:
        lines += ["", *table(["case", "engine / IPOPT (median step)",
                              "engine RTI / IPOPT (median step)",
                              "max first-thrust gap engine - IPOPT (N)"], ratios)]
    return lines


def series_name(s: Series) -> str:
    """'nmpc condensed', 'nmpc sparse rti', 'mdmpc'."""
    if s.controller != "nmpc":
        return s.controller
    return f"nmpc {s.formulation}{' rti' if s.rti else ''}"


def scaling(result: Scaling) -> list[str]:
    """Item 2."""
    rows = [[series_name(s.series), str(row.N), str(row.decision_variables),
             num(row.wall_ms.median), num(row.wall_ms.iqr), num(row.sqp_iter.median),
             num(row.qp_iter.median), flops(row.flops_measured), flops(row.flops_a_priori),
             f"{row.position_rmse_m:.6f}"]
            for s in result.series for row in s.rows]
    fits = [[series_name(s.series), num(s.wall_time_exponent, 3)] for s in result.series]
    return ["## Horizon scaling (Case I, per step after the first)", "",
            *table(["controller", "N", "vars/QP", "median ms", "IQR ms", "SQP it/step",
                    "QP it/step", "flops measured", "flops a priori", "RMSE (m)"], rows), "",
            *table(["controller", "fitted exponent of the median time in N"], fits), "",
            f"The sparse QP beats condensing from N = {result.wall_sparse_faster_from_N} on "
            "(the first N measured where its median step is shorter); `formulation='auto'` "
            "switches at N = 12."]


def backends(rows: list[BackendRow]) -> list[str]:
    """Item 3."""
    cells = [[b.backend, f"{b.success_rate:.2f}", num(b.run.wall_ms.median),
              num(b.run.wall_ms.p95), median(b.run.qp_iter),
              f"{b.max_first_thrust_gap_to_osqp_N:.2e}"] for b in rows]
    return ["## QP backends (centralized NMPC, N = 5, Case I)", "",
            *table(["backend", "success", "median ms", "p95 ms", "QP it/step",
                    "max first-thrust gap to native OSQP (N)"], cells)]


def controller_name(c: Controller) -> str:
    """'dmpc concurrent', 'mdmpc', ..."""
    return f"{c.name}{' concurrent' if c.concurrent else ''}"


def distributed(rows: list[DistributedRow]) -> list[str]:
    """Item 4."""
    cells = [[controller_name(d.controller), str(d.N), num(d.wall_ms.median),
              num(d.wall_ms.p95),
              "" if d.wall_slowest_subproblem_ms is None else num(
                  d.wall_slowest_subproblem_ms.median),
              "" if d.wall_handoff_ms is None else num(d.wall_handoff_ms.median),
              num(d.sqp_iter.median), num(d.sqp_iter.p95), flops(d.flops_a_priori),
              flops(d.flops_measured), f"{d.position_rmse_m:.4f}"] for d in rows]
    return ["## Distributed against centralized (Fig. 5; Case I, per update after the first)",
            "", "The slowest subproblem of an update is the ideal parallel time; the hand-off "
            "is concurrent DMPC's update beyond it.", "",
            *table(["controller", "N", "median ms", "p95 ms", "slowest subproblem ms",
                    "hand-off ms", "SQP it/update", "p95 SQP it/update",
                    "flops a priori (10)", "flops measured", "RMSE (m)"], cells)]


def profile(profiles: list[Profile]) -> list[str]:
    """Item 5."""
    lines: list[str] = []
    for p in profiles:
        name = f"{p.controller}{'' if p.compiled else ', Python loop'}"
        if lines:
            lines.append("")
        lines += [f"## Where the time of a {name} step goes (N = {p.N}, Case I; median step "
                  f"{num(p.wall_step_ms.median)} ms)", "",
                  "Each phase's median over the steps, in ms; the medians need not add up "
                  "to the step's.", ""]
        lines += [f"- {PHASES[phase]}: {num(ms)}" for phase, ms in p.wall_phase_median_ms.items()]
    return lines


def variant_name(v: Variant) -> str:
    """'condensed, Gauss-Newton, compiled', 'sparse, RTI, compiled', ..."""
    method = "RTI" if v.rti else ("exact Hessian" if v.hessian == "exact" else "Gauss-Newton")
    return f"{v.formulation}, {method}, {'compiled' if v.compiled else 'Python loop'}"


def variants(rows: list[VariantRow]) -> list[str]:
    """Item 6, NMPC."""
    cells = [[str(v.N), variant_name(v.variant), num(v.run.wall_ms.median),
              num(v.run.wall_ms.p95), median(v.run.sqp_iter), median(v.run.qp_iter),
              f"{v.run.position_rmse_m:.6f}", num(v.wall_osqp_update_us),
              num(v.wall_osqp_solve_us), num(v.wall_fixed_overhead_us_per_iteration),
              num(v.wall_all_but_solve_us_per_iteration)] for v in rows]
    return ["## Engine variants (centralized NMPC, Case I)", "",
            "Fixed overhead: the step's wall clock minus OSQP's own update and solve (its "
            "timers), per SQP iteration; the last column leaves OSQP's update (scaling, "
            "refactorization) in. Medians over the steps.", "",
            *table(["N", "variant", "median ms", "p95 ms", "SQP it/step", "QP it/step",
                    "RMSE (m)", "OSQP update us", "OSQP solve us", "fixed overhead us/it",
                    "all but the solve us/it"], cells)]


def hessians(rows: list[HessianRow]) -> list[str]:
    """Item 6, mDMPC."""
    cells = [[str(h.N), h.hessian, num(h.wall_ms.median), num(h.sqp_iter_per_subproblem.median),
              num(h.sqp_iter_per_subproblem.p95), f"{h.cap_hits} of {h.subproblem_solves}",
              num(h.admm_iter_per_qp.median), f"{h.position_rmse_m:.4f}"] for h in rows]
    return ["## mDMPC: Gauss-Newton against the exact Hessian (Case I, per update after the "
            "first)", "",
            *table(["N", "Hessian", "median ms", "SQP it/subproblem", "p95 SQP it/subproblem",
                    "solves at the SQP cap", "ADMM it/QP", "RMSE (m)"], cells)]


def interior_point(ip: InteriorPoint) -> list[str]:
    """Item 7."""
    log = np.log(1 / ip.eps)
    rows = [[row.problem, str(row.N), str(row.decision_variables), num(row.i_ip_measured.median),
             num(row.i_ip_a_priori), flops(row.flops_a_priori), flops(row.flops_measured)]
            for row in ip.rows]
    fits = [[f.problem, f"{f.constant:.2f}", f"{f.exponent_in_sqrt_Nm:.2f}",
             f"{f.a_priori_constant:.1f} (p = 1)"] for f in ip.fits]
    return ["## Interior-point iterations against (9) (Clarabel, condensed, Case I)", "",
            f"(9) expects i_IP = O(sqrt(N m) log(1/eps)); with its constant taken as 1 and "
            f"eps = {ip.eps:g}, i_IP = {log:.1f} sqrt(N m). The QP iteration counts of OSQP "
            "(ADMM) and DAQP (active set) measure other methods and do not belong in (9) "
            "(docs/engine.md). i_IP measured: a solve's iterations per QP, the median solve.",
            "", *table(["problem", "N", "N m", "i_IP measured", "i_IP a priori",
                        "flops (10) a priori", "flops (10), measured i_IP"], rows), "",
            *table(["problem", "fit i_IP = c (sqrt(N m))^p: c", "p", "(9)'s constant"], fits)]


def cold_start(rows: list[ColdStart]) -> list[str]:
    """Item 8."""
    cells = [[CACHES[c.cache], f"{c.wall_import_s:.2f}", f"{c.wall_build_s:.2f}",
              f"{c.wall_first_step_s:.3f}"] for c in rows]
    return ["## Cold start (a fresh process each: import, build NMPC N = 5, first step; s)",
            "", *table(["", "import", "build (kernels compile or load)", "first step"], cells)]


def acados(item: AcadosItem) -> list[str]:
    """Item 9."""
    if item.skipped is not None:
        return [f"## acados: {item.skipped}"]
    cells = []
    for p in item.rows:
        own = p.acados.wall_own_ms
        cells.append([
            str(p.N), "RTI" if p.rti else "SQP", num(p.engine.wall_ms.median),
            num(p.acados.wall_ms.median), "" if own is None else num(own.median),
            f"{p.wall_ratio_engine_to_acados_own:.2f}",
            f"{p.wall_ratio_engine_to_acados_python:.2f}",
            f"{median(p.engine.sqp_iter)} / {median(p.acados.sqp_iter)}",
            f"{p.engine.position_rmse_m:.6f} / {p.acados.position_rmse_m:.6f}",
            num(p.max_first_thrust_gap_N, 3), num(p.max_first_thrust_gap_after_1s_N, 3)])
    return ["## Against acados on the identical OCP (Case I; generated C, HPIPM)", "",
            "The engine's whole step from Python; acados' step from Python (its set and get "
            "calls in) and its own time_tot (the C solver alone). RTI: the engine's "
            "real-time iteration against acados' SQP-RTI. Medians over the steps.", "",
            *table(["N", "mode", "engine ms", "acados from Python ms", "acados own ms",
                    "engine / acados own", "engine / acados from Python",
                    "SQP it/step engine / acados", "RMSE engine / acados (m)",
                    "max first-thrust gap (N)", "after 1 s (N)"], cells)]


def coordination(rows: list[coordination_study.Row]) -> list[str]:
    """Item 10, in the coordination study's table (docs/distributed.md, "Coordination")."""
    return ["## Coordination schemes (Case I, DMPC; the gap to the centralized optimum per "
            "step)", "",
            "Per scheme and passes P a step: the last-10 s (or last third) mean position "
            "error, the relative cost gap and |F(0) - F*(0)| per step (median, maximum), SQP "
            "iterations per subproblem solve, safe fallbacks, communication rounds a step, and "
            "the median ideal-parallel time per update (each pass's slowest solve, or every "
            "solve in sequence).", "", *coordination_study.table(rows).splitlines()]

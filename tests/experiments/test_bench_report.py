"""bench.md from recorded rows: every column holds its own number, every ratio the right way up.

Each row is made by hand with distinct numbers, rendered, and read back by column name,
so a mislabelled column, a swapped pair or an inverted ratio shows as a wrong cell.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from experiments.bench import report
from experiments.bench.config import BenchConfig
from experiments.bench.item1_peers import PeerCase, Solver
from experiments.bench.item2_scaling import Scaling, ScalingRow, ScalingSeries, Series
from experiments.bench.item3_backends import BackendRow
from experiments.bench.item4_distributed import Controller, DistributedRow
from experiments.bench.item5_profile import Phase, Profile, phases_ms
from experiments.bench.item6_variants import HessianRow, Variant, VariantRow
from experiments.bench.item7_interior_point import IP_EPS, InteriorPoint, InteriorPointRow
from experiments.bench.item8_cold_start import Cache, ColdStart
from experiments.bench.item9_acados import AcadosItem, AcadosParity
from experiments.bench.loop import SolverRun
from experiments.bench.progress import Progress, Work
from experiments.bench.records import as_json, from_json
from experiments.bench.stats import Spread

RECORDED_ACADOS = Path(__file__).parents[1] / "data" / "bench_acados.json"


def spread(median, iqr=0.0, p95=None, count=10):
    return Spread(median, iqr, median if p95 is None else p95, count)


def solver_run(ms, rmse=0.04, failures=0, thrust=500.0, sqp=2.0, qp=30.0, own=None):
    return SolverRun(spread(ms, ms / 10, ms * 2), rmse, failures, thrust,
                     None if sqp is None else spread(sqp), None if qp is None else spread(qp),
                     None if own is None else spread(own))


def tables(markdown: str) -> list[list[dict[str, str]]]:
    """Every markdown table, as rows keyed by the header's column names."""
    out, lines = [], markdown.splitlines()
    for i, line in enumerate(lines):
        if line.startswith("|") and i + 1 < len(lines) and lines[i + 1].startswith("|---"):
            head = [c.strip() for c in line.strip("|").split("|")]
            rows = []
            for body in lines[i + 2:]:
                if not body.startswith("|"):
                    break
                rows.append(dict(zip(head, (c.strip() for c in body.strip("|").split("|")),
                                     strict=True)))
            out.append(rows)
    return out


def table_with(markdown: str, column: str) -> list[dict[str, str]]:
    found = [t for t in tables(markdown) if t and column in t[0]]
    assert len(found) == 1, (column, len(found))
    return found[0]


def test_a_spread_is_the_median_its_iqr_and_p95():
    s = Spread.of([5.0, 1.0, 4.0, 2.0, 3.0])
    assert (s.median, s.iqr, s.p95, s.count) == (3.0, 2.0, pytest.approx(4.8), 5)
    with pytest.raises(ValueError, match="at least one"):
        Spread.of([])


def test_peers_columns_and_the_ratios_to_ipopt():
    case = PeerCase("sine", 5, {Solver.ENGINE: solver_run(0.5, rmse=0.041, qp=60.0),
                                Solver.ENGINE_RTI: solver_run(0.25, sqp=1.0),
                                Solver.IPOPT: solver_run(2.0, qp=None, thrust=499.0),
                                Solver.SQPMETHOD: solver_run(4.0, failures=7, qp=None)}, 0.125)
    md = "\n".join(report.peers([case]))
    rows = {r["solver"]: r for r in table_with(md, "failures")}
    engine, ipopt = rows["engine (native OSQP)"], rows["CasADi + IPOPT"]
    assert (engine["median ms"], engine["IQR ms"], engine["p95 ms"]) == ("0.5", "0.05", "1")
    assert (engine["QP it/step"], engine["RMSE (m)"]) == ("60", "0.041000")
    assert ipopt["QP it/step"] == "not reported" and ipopt["max thrust (N)"] == "499.0"
    assert rows["CasADi sqpmethod + OSQP"]["failures"] == "7"
    assert rows["engine RTI"]["NLP it/step"] == "1"
    ratio = table_with(md, "engine / IPOPT (median step)")[0]
    assert ratio["engine / IPOPT (median step)"] == "0.25"  # 0.5 / 2, not 2 / 0.5
    assert ratio["engine RTI / IPOPT (median step)"] == "0.125"
    assert ratio["max first-thrust gap engine - IPOPT (N)"] == "0.125"


def test_peers_without_casadi_have_no_ratio_table():
    case = PeerCase("eight", 5, {Solver.ENGINE: solver_run(0.5),
                                 Solver.ENGINE_RTI: solver_run(0.25)}, None)
    assert case.wall_ratio_engine_to_ipopt is None
    md = "\n".join(report.peers([case]))
    assert len(tables(md)) == 1 and "engine / IPOPT" not in md


def scaling_row(N, ms, sqp=2.0):
    return ScalingRow(N, 4 * N, spread(ms, 0.01), spread(sqp), spread(50.0 + N), 1e5 * N,
                      2e5 * N, 0.04)


def test_scaling_columns_the_fitted_exponent_and_the_crossover():
    condensed = ScalingSeries(Series("nmpc", "condensed", False),
                              (scaling_row(5, 0.1), scaling_row(10, 0.4), scaling_row(20, 1.6)))
    sparse = ScalingSeries(Series("nmpc", "sparse", False),
                           (scaling_row(5, 0.2), scaling_row(10, 0.4), scaling_row(20, 0.8)))
    result = Scaling((condensed, sparse))
    assert condensed.wall_time_exponent == pytest.approx(2.0)  # 0.1 (N/5)^2
    assert sparse.wall_time_exponent == pytest.approx(1.0)
    assert result.wall_sparse_faster_from_N == 20  # N = 10 is a tie, not faster
    md = "\n".join(report.scaling(result))
    row = [r for r in table_with(md, "vars/QP") if r["controller"] == "nmpc condensed"][1]
    assert (row["N"], row["vars/QP"], row["median ms"], row["QP it/step"]) == ("10", "40",
                                                                              "0.4", "60")
    assert (row["flops measured"], row["flops a priori"]) == ("1e+06", "2e+06")
    fits = {r["controller"]: r for r in table_with(md, "fitted exponent of the median time in N")}
    assert fits["nmpc sparse"]["fitted exponent of the median time in N"] == "1"
    assert "from N = 20 on" in md


def test_backend_success_rate_and_gap():
    row = BackendRow("daqp", 60, solver_run(0.3, failures=15, qp=None), 1.5e-5)
    assert row.success_rate == 0.75
    cells = table_with("\n".join(report.backends([row])), "success")[0]
    assert (cells["success"], cells["median ms"], cells["p95 ms"]) == ("0.75", "0.3", "0.6")
    assert cells["QP it/step"] == "not reported"
    assert cells["max first-thrust gap to native OSQP (N)"] == "1.50e-05"


def test_distributed_columns():
    rows = [DistributedRow(Controller("nmpc"), 5, spread(0.1, p95=0.2), None, None, spread(2.0),
                           8e5, 4e5, 0.0708),
            DistributedRow(Controller("dmpc", True), 5, spread(0.4, p95=0.9), spread(0.05),
                           spread(0.15), spread(7.0, p95=12.0), 3e4, 2e4, 0.1097)]
    cells = table_with("\n".join(report.distributed(rows)), "hand-off ms")
    nmpc, dmpc = cells
    assert nmpc["controller"] == "nmpc" and nmpc["slowest subproblem ms"] == ""
    assert dmpc["controller"] == "dmpc concurrent"
    assert (dmpc["median ms"], dmpc["p95 ms"], dmpc["slowest subproblem ms"],
            dmpc["hand-off ms"]) == ("0.4", "0.9", "0.05", "0.15")
    assert (dmpc["SQP it/update"], dmpc["p95 SQP it/update"]) == ("7", "12")
    assert (dmpc["flops a priori (10)"], dmpc["flops measured"]) == ("3e+04", "2e+04")
    assert dmpc["RMSE (m)"] == "0.1097"


def test_profile_phases_are_the_timers_differences_and_named():
    timers = {"qp": 4e-5, "qp_update": 1e-5, "qp_solve": 2e-5, "engine": 1e-5, "total": 5e-5}
    phases = phases_ms(timers, 8e-5)
    assert phases == pytest.approx({Phase.QP_UPDATE: 0.01, Phase.QP_SOLVE: 0.02,
                                    Phase.QP_HANDOVER: 0.01, Phase.ENGINE: 0.01,
                                    Phase.CONTROLLER: 0.03})
    md = "\n".join(report.profile([Profile("mdmpc", True, 5, spread(0.5), phases)]))
    assert "a mdmpc step goes (N = 5, Case I; median step 0.5 ms)" in md
    assert "- QP solve (OSQP's timer: ADMM): 0.02" in md
    assert "- controller (reference, warm start, assumed trajectories, contraction): 0.03" in md


def test_variant_names_and_overhead_columns():
    row = VariantRow(40, Variant("sparse", "gauss-newton", False, True), solver_run(1.1),
                     359.0, 571.0, 84.8, 264.0)
    cells = table_with("\n".join(report.variants([row])), "fixed overhead us/it")[0]
    assert cells["variant"] == "sparse, RTI, Python loop"
    assert (cells["OSQP update us"], cells["OSQP solve us"]) == ("359", "571")
    assert (cells["fixed overhead us/it"], cells["all but the solve us/it"]) == ("84.8", "264")
    exact = Variant("condensed", "exact", True, False)
    assert report.variant_name(exact) == "condensed, exact Hessian, compiled"


def test_mdmpc_hessian_columns():
    row = HessianRow(40, "exact", spread(23.7), spread(9.0, p95=31.0), 447, 3, spread(192.0),
                     0.1414)
    cells = table_with("\n".join(report.hessians([row])), "solves at the SQP cap")[0]
    assert (cells["N"], cells["Hessian"], cells["median ms"]) == ("40", "exact", "23.7")
    assert (cells["SQP it/subproblem"], cells["p95 SQP it/subproblem"]) == ("9", "31")
    assert cells["solves at the SQP cap"] == "3 of 447" and cells["ADMM it/QP"] == "192"


def test_interior_point_a_priori_iterations_and_fit():
    rows = tuple(InteriorPointRow("centralized", N, 4 * N, spread(3.0 * np.sqrt(4 * N) ** 0.5),
                                  1e6, 2e5) for N in (5, 20))
    ip = InteriorPoint(IP_EPS, rows)
    assert rows[0].i_ip_a_priori == pytest.approx(np.sqrt(20) * np.log(1e8))
    (fit,) = ip.fits
    assert (fit.constant, fit.exponent_in_sqrt_Nm) == (pytest.approx(3.0), pytest.approx(0.5))
    md = "\n".join(report.interior_point(ip))
    cells = table_with(md, "i_IP a priori")[0]
    assert (cells["N m"], cells["i_IP measured"], cells["i_IP a priori"]) == ("20", "6.344",
                                                                               "82.38")
    fitted = table_with(md, "(9)'s constant")[0]
    assert (fitted["fit i_IP = c (sqrt(N m))^p: c"], fitted["p"]) == ("3.00", "0.50")


def test_cold_start_columns():
    rows = [ColdStart(Cache.EMPTY, 1.5, 42.0, 0.25), ColdStart(Cache.WARM, 1.25, 2.5, 0.125)]
    cells = table_with("\n".join(report.cold_start(rows)), "first step")
    assert cells[0][""] == "first-ever compile (empty numba cache)"
    assert (cells[1]["import"], cells[1]["build (kernels compile or load)"],
            cells[1]["first step"]) == ("1.25", "2.50", "0.125")


def test_acados_parity_per_n_with_both_ratios():
    row = AcadosParity(20, False, solver_run(0.6, rmse=0.040798, sqp=2.0),
                       solver_run(0.8, rmse=0.040707, sqp=4.0, own=0.2), 30.5, 0.125)
    assert row.wall_ratio_engine_to_acados_own == pytest.approx(3.0)
    assert row.wall_ratio_engine_to_acados_python == pytest.approx(0.75)
    cells = table_with("\n".join(report.acados(AcadosItem((row,), None))), "acados own ms")[0]
    assert (cells["N"], cells["mode"], cells["engine ms"]) == ("20", "SQP", "0.6")
    assert (cells["acados from Python ms"], cells["acados own ms"]) == ("0.8", "0.2")
    assert cells["engine / acados own"] == "3.00"
    assert cells["engine / acados from Python"] == "0.75"
    assert cells["SQP it/step engine / acados"] == "2 / 4"
    assert cells["RMSE engine / acados (m)"] == "0.040798 / 0.040707"
    assert cells["max first-thrust gap (N)"] == "30.5" and cells["after 1 s (N)"] == "0.125"


def test_a_recorded_acados_run_renders_each_n_and_mode():
    """Rows of a real item 9 run (the command is in the file), read back and rendered."""
    recorded = json.loads(RECORDED_ACADOS.read_text())
    item = from_json(AcadosItem, recorded["acados"])
    cells = table_with("\n".join(report.acados(item)), "acados own ms")
    assert [(c["N"], c["mode"]) for c in cells] == [(str(p.N), "RTI" if p.rti else "SQP")
                                                    for p in item.rows]
    for p, c in zip(item.rows, cells, strict=True):
        own = p.acados.wall_own_ms.median
        assert float(c["engine / acados own"]) == pytest.approx(
            p.engine.wall_ms.median / own, abs=0.005)
        assert float(c["acados own ms"]) == pytest.approx(own, rel=1e-3)
        assert own < p.acados.wall_ms.median  # its C solver is inside its Python call
    assert as_json(item) == recorded["acados"]  # the file is what the bench writes


def test_a_skipped_acados_is_one_line():
    lines = report.acados(AcadosItem((), "acados is skipped: ACADOS_SOURCE_DIR is not set"))
    assert lines == ["## acados: acados is skipped: ACADOS_SOURCE_DIR is not set"]


def test_coordination_columns():
    from experiments.coordination import Point, Row

    row = Row(Point("eight", 20, "sensitivity w=0.5", 3, 0.05), 0.0123, 2.5e-3, 7.25e-3,
              1.5, 6.75, 2.25, 4, 9.0, 1.375)
    [cells] = table_with("\n".join(report.coordination([row])), "gap med")
    assert cells == {"case": "eight", "N": "20", "scheme": "sensitivity w=0.5", "P": "3",
                     "loss": "0.05", "err (m)": "0.0123", "gap med": "2.50e-03",
                     "gap max": "7.25e-03", "dF0 med (N)": "1.5", "dF0 max (N)": "6.75",
                     "SQP/solve": "2.25", "fallbacks": "4", "rounds": "9",
                     "ideal-par ms": "1.4"}
    assert from_json(Row, json.loads(json.dumps(as_json(row)))) == row


def test_rows_go_to_json_with_their_ratios_and_come_back_equal():
    case = PeerCase("sine", 5, {Solver.ENGINE: solver_run(0.5), Solver.IPOPT: solver_run(2.0),
                                Solver.ENGINE_RTI: solver_run(0.25)}, 0.1)
    data = json.loads(json.dumps(as_json(case), allow_nan=False))
    assert data["wall_ratio_engine_to_ipopt"] == 0.25
    assert data["runs"]["casadi_ipopt"]["qp_iter"]["median"] == 30.0
    assert from_json(PeerCase, data) == case
    series = ScalingSeries(Series("mdmpc", "auto", False), (scaling_row(5, 0.5),))
    data = as_json(series)
    assert data["wall_time_exponent"] is None  # NaN with one N: JSON's null, not NaN
    assert from_json(ScalingSeries, data) == series
    config = BenchConfig(clock="cost")
    assert as_json(config)["repeatable"] is True and from_json(BenchConfig, as_json(config)) \
        == config


class RecordingBar:
    def __init__(self):
        self.updates, self.descriptions, self.written = [], [], []

    def update(self, n):
        self.updates.append(n)

    def set_description_str(self, text):
        self.descriptions.append(text)

    def write(self, text, file=None):
        self.written.append(text)


def test_a_work_moves_the_bar_by_its_weight_exactly_however_it_ticks():
    bar = RecordingBar()
    progress = Progress(bar)
    progress.item = "[2/9] scaling:"
    work = Work("nmpc N=5", None, steps=10, step_ms=2.0, fixed_ms=5.0)
    with progress.doing(work) as tick:
        for _ in range(12):  # two more than planned: the bar does not overrun
            tick(1)
    assert sum(bar.updates) == work.units == 25_000  # whole microseconds: exact sums
    assert bar.descriptions == ["[2/9] scaling: nmpc N=5"]
    with progress.doing(Work("short", None, steps=10, step_ms=1.0)) as tick:
        tick(3)  # a run that ended early still completes its share
    assert sum(bar.updates) == 35_000


def test_notices_on_stderr_are_written_above_the_bar():
    import sys

    bar = RecordingBar()
    with Progress(bar).messages_above_the_bar():
        sys.stderr.write("sqpmpc: compiled the SQP kernels in 30.0 s (first use; ...)\n")
        sys.stderr.write("partial")
        sys.stderr.flush()
    assert bar.written == ["sqpmpc: compiled the SQP kernels in 30.0 s (first use; ...)",
                           "partial"]

"""Each vehicle's parameters are its documents', and the second vehicle's limits are its own.

The Falcon's numbers are read from docs/model.md (its table, B and the limits), the
BlueROV2's from docs/your-own-vehicle.md and the module docstring of models/bluerov2.py,
which cite M. von Benzon et al. (J. Mar. Sci. Eng. 2022, Table A1) and the T200's reverse
thrust at 16 V. Nothing expected here is read from the code under test.
"""

import ast
import re
from pathlib import Path

import numpy as np
import pytest

import models.bluerov2 as bluerov2_module
from models.bluerov2 import BLUEROV2, BlueROV2, PoolSine
from models.falcon import FALCON, FalconReference, FalconVehicle, allocation
from sqpmpc.controllers import DMPC, MDMPC, NMPC
from sqpmpc.simulation import simulate

DOCS = Path(__file__).resolve().parents[2] / "docs"


def _model_md() -> str:
    return (DOCS / "model.md").read_text()


def test_the_falcons_parameters_are_docs_model_mds_table():
    text = _model_md()
    rows = {}  # the parameter table: name -> its numbers
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and re.fullmatch(r"-?\d[-\d., ]*", cells[1]):
            rows[cells[0]] = [float(v) for v in cells[1].split(",")]
    assert rows["rigid-body mass m"] == [116.0] and FALCON.m == 116.0
    assert rows["rigid-body yaw inertia I_z"] == [13.1] and FALCON.I_z == 13.1
    triples = {"added mass X_udot, Y_vdot, N_rdot": ("X_udot", "Y_vdot", "N_rdot"),
               "linear damping X_u, Y_v, N_r": ("X_u", "Y_v", "N_r"),
               "quadratic damping D_u, D_v, D_r": ("D_u", "D_v", "D_r")}
    for row, names in triples.items():
        assert [getattr(FALCON, n) for n in names] == rows[row], row
    inertias = next(v for k, v in rows.items() if k.startswith("M_udot"))
    np.testing.assert_allclose([FALCON.M_udot, FALCON.M_vdot, FALCON.M_rdot], inertias,
                               rtol=1e-12)


def test_the_falcons_thrusters_are_docs_model_mds_b_and_limits():
    text = _model_md()
    block = text[text.index("B = [["):text.index("and |u_i|")]
    B = np.array(ast.literal_eval(block.split("=", 1)[1].strip()))
    np.testing.assert_array_equal(allocation.B, B)
    np.testing.assert_array_equal(FalconVehicle().B, B)
    assert re.search(r"\|u_i\| <= (\d+) N", text).group(1) == "500"
    assert FalconVehicle().thrust_limit == 500.0
    assert "500 / ||B+||_inf = 318.1 N (12)" in text and "the authors' rounding, 318 N" in text
    assert allocation.TAU_MAX == pytest.approx(318.1, abs=0.05)
    assert FalconVehicle().force_limit == 318.0


def _documented_bluerov2() -> dict[str, float]:
    """The keyword arguments of the BlueROV2's FalconParameters in docs/your-own-vehicle.md."""
    text = (DOCS / "your-own-vehicle.md").read_text()
    call = re.search(r"BLUEROV2 = FalconParameters\((.*?)\)", text, re.S).group(1)
    return {name: float(value) for name, value in re.findall(r"(\w+)=(-?[\d.]+)", call)}


def test_the_bluerov2s_parameters_are_its_documents():
    documented = _documented_bluerov2()
    assert set(documented) == {"m", "I_z", "X_udot", "Y_vdot", "N_rdot", "X_u", "Y_v", "N_r",
                               "D_u", "D_v", "D_r"}
    # von Benzon et al. 2022, Table A1, as docs/your-own-vehicle.md cites it
    assert documented == {"m": 13.5, "I_z": 0.37, "X_udot": -6.36, "Y_vdot": -7.12,
                          "N_rdot": -0.222, "X_u": 13.7, "Y_v": 0.0, "N_r": 0.0, "D_u": 141.0,
                          "D_v": 217.0, "D_r": 1.15}
    for name, value in documented.items():
        assert getattr(BLUEROV2, name) == value, name
    doc = bluerov2_module.__doc__
    assert "+-45 degrees" in doc and "x = +-0.156 m and y = +-0.111 m" in doc
    assert "which is 40 N" in doc


def _documented_b() -> np.ndarray:
    """B of the four T200s, from the geometry the module's docstring gives.

    At (+-0.156, +-0.111) m, pushing at +-45 degrees: each column is
    [cos a, sin a, x sin a - y cos a].
    """
    columns = []
    for (x, y), a in zip([(0.156, 0.111), (0.156, -0.111), (-0.156, 0.111), (-0.156, -0.111)],
                         np.deg2rad([-45.0, 45.0, -135.0, 135.0]), strict=True):
        columns.append([np.cos(a), np.sin(a), x * np.sin(a) - y * np.cos(a)])
    return np.array(columns).T


def test_the_bluerov2s_limits_are_its_own_not_the_falcons():
    rov = BlueROV2()
    np.testing.assert_allclose(rov.B, _documented_b(), rtol=0, atol=1e-15)
    assert rov.thrust_limit == 40.0
    box = 40.0 / np.abs(np.linalg.pinv(_documented_b())).sum(axis=1).max()  # (12)
    assert rov.force_limit == pytest.approx(box, rel=1e-12)
    assert round(rov.force_limit, 1) == 19.7  # docs/your-own-vehicle.md: "that is 19.7 N"
    reference = FalconReference(PoolSine(), BLUEROV2)
    nmpc = NMPC(rov, reference, horizon=5)
    np.testing.assert_array_equal(nmpc.ocp.lb, np.full((5, 4), -40.0))
    np.testing.assert_array_equal(nmpc.ocp.ub, np.full((5, 4), 40.0))
    for prob in DMPC(rov, reference, horizon=5).problems(5):
        np.testing.assert_array_equal(prob.ocp.ub, np.full((5, 1), box))
        np.testing.assert_array_equal(prob.ocp.lb, np.full((5, 1), -box))


@pytest.mark.parametrize("kind", ["nmpc", "dmpc", "mdmpc"])
def test_the_bluerov2s_closed_loop_commands_stay_within_40_n_a_thruster(kind):
    """From an offset the commands saturate at the BlueROV2's limits, never beyond them.

    Judged on the computed commands (their pre-clip excess), not only on the applied
    thrusts, which are clipped. NMPC's thrusts reach 40 N; the distributed controllers'
    forces reach their 19.7 N box (whose corners allocate to 40 N), and never exceed it:
    with the Falcon's limits they would go beyond both.
    """
    from models.falcon import Backstepping, step

    rov = BlueROV2()
    reference = FalconReference(PoolSine(), BLUEROV2, duration=10.0)
    law = Backstepping(reference, BLUEROV2)
    ctrl = {"nmpc": lambda: NMPC(rov, reference, horizon=5, law=law),
            "dmpc": lambda: DMPC(rov, reference, horizon=5, law=law),
            "mdmpc": lambda: MDMPC(rov, reference, horizon=5, law=law)}[kind]()
    result = simulate(lambda x, tau: step(x, tau, BLUEROV2), ctrl, reference,
                      np.array([0.6, -0.5, 0.5, 0.0, 0.0, 0.0]), 40, 0.1,
                      channels=rov.channels)
    assert not any(str(s).startswith("fallback") for s in result.status)
    assert np.all(result.preclip_excess <= 1e-6)
    assert np.abs(result.thrusts).max() <= 40.0 * (1 + 1e-9)
    if kind == "nmpc":
        assert np.abs(result.thrusts).max() >= 0.99 * 40.0  # the limit binds
    else:
        assert np.abs(result.tau).max() <= rov.force_limit * (1 + 1e-9)
        assert np.abs(result.tau).max() >= 0.99 * rov.force_limit  # the box binds

"""The sweep's figures draw what their axes say, run by run."""

from types import SimpleNamespace

import numpy as np

from experiments.sweep import plots


def _run(ctrl, dx, dy, converged, plant_error=0.0, scale=0.0):
    return {"trajectory": "circle", "controller": ctrl, "offset_x": dx, "offset_y": dy,
            "converged": converged, "plant_error": plant_error, "disturbance_scale": scale}


def test_each_nominal_run_is_one_marker_at_its_offset_named_by_its_outcome(monkeypatch, tmp_path):
    figures = []
    monkeypatch.setattr(plots, "save_figure", lambda fig, path: figures.append(fig))
    axis = np.linspace(-1, 1, 3)  # a flat (26) map: the test is about the markers
    monkeypatch.setattr(plots, "_condition_map",
                        lambda traj, half, steps: (axis, np.full((3, 3), 10.0), 1.0))
    rows = [_run("nmpc", 0.1, 0.2, True), _run("nmpc", -0.3, 0.4, False),
            _run("nmpc", 0.5, -0.5, True), _run("nmpc", 0.9, 0.9, True, plant_error=0.2),
            _run("mdmpc", 0.6, 0.1, False, scale=1.0)]
    design = SimpleNamespace(trajectories=("circle",), controllers=("nmpc", "mdmpc"),
                             position_offset=1.0, steps=10)
    plots._region_of_attraction(rows, design, tmp_path / "region_of_attraction")
    (fig,) = figures
    nmpc, mdmpc = fig.axes[:2]
    series = {c.get_label(): c.get_offsets().tolist() for c in nmpc.collections
              if c.get_offsets().size}
    assert series == {"converged": [[0.1, 0.2], [0.5, -0.5]], "not converged": [[-0.3, 0.4]]}
    assert not [c for c in mdmpc.collections if c.get_offsets().size]  # another plant's run
    assert [t.get_text() for t in nmpc.get_legend().get_texts()] == ["converged",
                                                                       "not converged"]
    plots.plt.close(fig)


def test_the_success_panel_is_each_controllers_converged_fraction_by_chi_0(monkeypatch, tmp_path):
    figures = []
    monkeypatch.setattr(plots, "save_figure", lambda fig, path: figures.append(fig))
    chi = [0.0, 0.1, 0.45, 0.5, 0.95, 1.0]  # bins of width 0.2 from 0 to 1
    converged = [True, False, True, True, False, False]
    rows = [{"trajectory": "circle", "controller": "nmpc", "chi0_norm": c, "converged": ok,
             "theorem3_lhs": 1.0 + c} for c, ok in zip(chi, converged, strict=True)]
    design = SimpleNamespace(trajectories=("circle",), controllers=("nmpc",))
    plots._theorem3(rows, design, tmp_path / "theorem3")
    (fig,) = figures
    right = fig.axes[1]
    (line,) = right.get_lines()
    np.testing.assert_allclose(line.get_xdata(), [0.1, 0.3, 0.5, 0.7, 0.9], atol=1e-8)
    np.testing.assert_array_equal(line.get_ydata(), [0.5, np.nan, 1.0, np.nan, 0.0])
    assert (right.get_xlabel(), right.get_ylabel()) == ("||chi(0)||", "converged runs (fraction)")
    assert line.get_marker() == "o"  # a bin is a point: empty bins break the line
    plots.plt.close(fig)

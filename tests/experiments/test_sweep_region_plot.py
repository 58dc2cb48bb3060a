"""The region-of-attraction figure: one marker per run of the most nominal plant, at its offset."""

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
    plots._region_of_attraction(rows, design, tmp_path)
    (fig,) = figures
    nmpc, mdmpc = fig.axes[:2]
    series = {c.get_label(): c.get_offsets().tolist() for c in nmpc.collections
              if c.get_offsets().size}
    assert series == {"converged": [[0.1, 0.2], [0.5, -0.5]], "not converged": [[-0.3, 0.4]]}
    assert not [c for c in mdmpc.collections if c.get_offsets().size]  # another plant's run
    assert [t.get_text() for t in nmpc.get_legend().get_texts()] == ["converged",
                                                                       "not converged"]
    plots.plt.close(fig)

"""save_figure: every format is cropped to one tight box, drawn from one layout."""

import re

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.layout_engine import ConstrainedLayoutEngine, TightLayoutEngine
from PIL import Image

from experiments.plotting import DPI, save_figure


def _figure():
    """Two panels under constrained layout, one with a twin axis, labels to make room for."""
    fig, axes = plt.subplots(1, 2, figsize=(6, 3), layout="constrained")
    for ax in axes:
        ax.plot([0, 1], [0, 1], label="a line")
        ax.set_ylabel("a long label (m)")
    twin = axes[1].twinx()
    twin.plot([0, 1], [1, 0])
    twin.set_ylabel("the twin's label")
    axes[0].legend(loc="upper left", bbox_to_anchor=(1.0, 1.0))  # outside its axes
    fig.suptitle("a title")
    return fig


def _pixels(path):
    return np.asarray(Image.open(path).convert("RGBA"))


def _pdf_inches(path):
    x0, y0, x1, y1 = map(float, re.search(rb"/MediaBox \[ *([\d.]+) ([\d.]+) ([\d.]+) ([\d.]+)",
                                          path.read_bytes()).groups())
    return (x1 - x0) / 72, (y1 - y0) / 72  # PDF points


def test_every_format_is_what_savefig_itself_crops_tight(tmp_path):
    fig = _figure()
    save_figure(fig, tmp_path / "saved", ("png", "pdf"))
    assert not plt.fignum_exists(fig.number)  # closed
    reference = _figure()  # savefig's own crop, laid out and drawn per format
    reference.savefig(tmp_path / "reference.png", dpi=DPI, bbox_inches="tight")
    reference.savefig(tmp_path / "reference.pdf", bbox_inches="tight")
    plt.close(reference)
    np.testing.assert_array_equal(_pixels(tmp_path / "saved.png"),
                                  _pixels(tmp_path / "reference.png"))
    height, width = _pixels(tmp_path / "saved.png").shape[:2]
    pdf, ref_pdf = _pdf_inches(tmp_path / "saved.pdf"), _pdf_inches(tmp_path / "reference.pdf")
    for saved_in, png_px, ref_in in zip(pdf, (width, height), ref_pdf, strict=True):
        assert abs(saved_in - png_px / DPI) <= 2 / DPI  # the PNG's box, at 72 points an inch
        assert abs(saved_in - ref_in) <= 2 / DPI


@pytest.mark.parametrize("rc", [{}, {"figure.autolayout": True},
                                {"figure.constrained_layout.use": True}])
def test_the_layout_runs_once_and_each_format_is_one_draw(tmp_path, monkeypatch, rc):
    calls = {"layout": 0, "draw": 0}

    def counted(name, method):
        def wrapper(self, *args, **kwargs):
            calls[name] += 1
            return method(self, *args, **kwargs)
        return wrapper

    for engine in (ConstrainedLayoutEngine, TightLayoutEngine):
        monkeypatch.setattr(engine, "execute", counted("layout", engine.execute))
    monkeypatch.setattr(Figure, "draw", counted("draw", Figure.draw))
    with matplotlib.rc_context(rc):
        save_figure(_figure(), tmp_path / "saved", ("png", "pdf", "svg"))
    assert calls == {"layout": 1, "draw": 1 + 3}


@pytest.mark.parametrize("rc", [{"figure.autolayout": True},
                                {"figure.constrained_layout.use": True}])
def test_a_later_format_keeps_the_first_layout_whatever_the_rc_settings(tmp_path, rc):
    with matplotlib.rc_context(rc):
        save_figure(_figure(), tmp_path / "alone", ("png",))
        save_figure(_figure(), tmp_path / "after", ("pdf", "png"))
    np.testing.assert_array_equal(_pixels(tmp_path / "after.png"),
                                  _pixels(tmp_path / "alone.png"))

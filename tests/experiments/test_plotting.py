"""save_figure: every format is cropped to one tight box, drawn from one layout."""

import re

import matplotlib.pyplot as plt
from PIL import Image

from experiments.plotting import DPI, save_figure


def _figure():
    """Two panels under constrained layout, with labels the layout must make room for."""
    fig, axes = plt.subplots(1, 2, figsize=(6, 3), layout="constrained")
    for ax in axes:
        ax.plot([0, 1], [0, 1])
        ax.set_ylabel("a long label (m)")
    fig.suptitle("a title")
    return fig


def _pdf_inches(path):
    x0, y0, x1, y1 = map(float, re.search(rb"/MediaBox \[ *([\d.]+) ([\d.]+) ([\d.]+) ([\d.]+)",
                                          path.read_bytes()).groups())
    return (x1 - x0) / 72, (y1 - y0) / 72  # PDF points


def test_every_format_is_the_tight_box_that_savefig_itself_would_crop(tmp_path):
    fig = _figure()
    save_figure(fig, tmp_path / "saved", ("png", "pdf"))
    assert not plt.fignum_exists(fig.number)  # closed
    reference = _figure()  # savefig's own crop, laid out and drawn per format
    reference.savefig(tmp_path / "reference.png", dpi=DPI, bbox_inches="tight")
    reference.savefig(tmp_path / "reference.pdf", bbox_inches="tight")
    plt.close(reference)
    width, height = Image.open(tmp_path / "saved.png").size
    ref_width, ref_height = Image.open(tmp_path / "reference.png").size
    assert abs(width - ref_width) <= 2 and abs(height - ref_height) <= 2  # pixels
    pdf, ref_pdf = _pdf_inches(tmp_path / "saved.pdf"), _pdf_inches(tmp_path / "reference.pdf")
    for saved_in, png_px, ref_in in zip(pdf, (width, height), ref_pdf, strict=True):
        assert abs(saved_in - png_px / DPI) <= 2 / DPI  # the PNG's box, at 72 points an inch
        assert abs(saved_in - ref_in) <= 2 / DPI

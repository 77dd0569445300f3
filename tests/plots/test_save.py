"""``save_figure``: one file per requested format, each whole and written atomically; the PNG at
the requested resolution; PDF and SVG the same bytes for the same figure; bad formats and
resolutions refused before anything is written."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
from matplotlib.figure import Figure

from workbench.errors import InputError
from workbench.plots import DEFAULT_DPI, FORMATS, MAX_DPI, save_figure

PNG = b"\x89PNG\r\n\x1a\n"


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) of a PNG, read from its IHDR chunk; fails on anything else."""
    data = Path(path).read_bytes()
    assert data[:8] == PNG and data[12:16] == b"IHDR", path
    assert data[-8:-4] == b"IEND", f"{path}: cut short"
    return struct.unpack(">II", data[16:24])


def _figure() -> Figure:
    fig = Figure(figsize=(4.0, 2.5), layout="constrained")
    ax = fig.add_subplot()
    ax.plot([0, 1, 2], [0, 1, 4], label="x²")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("x [m]")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1))
    return fig


def test_each_requested_format_is_written_whole(tmp_path):
    fig = _figure()
    paths = save_figure(fig, tmp_path / "plot", formats=("png", "pdf", "svg"), dpi=150)
    assert paths == [tmp_path / "plot.png", tmp_path / "plot.pdf", tmp_path / "plot.svg"]
    assert png_size(paths[0]) == (round(4.0 * 150), round(2.5 * 150))  # figsize × dpi: the layout keeps the size
    pdf = paths[1].read_bytes()
    assert pdf.startswith(b"%PDF-") and pdf.rstrip().endswith(b"%%EOF")
    svg = paths[2].read_text(encoding="utf-8")
    assert "<svg" in svg and svg.rstrip().endswith("</svg>")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plot.pdf", "plot.png", "plot.svg"]  # no temporary left


def test_default_is_one_png_at_the_default_resolution(tmp_path):
    assert DEFAULT_DPI >= 150  # a figure a paper would take
    (path,) = save_figure(_figure(), tmp_path / "plot.png")
    assert path == tmp_path / "plot.png"
    assert png_size(path) == (round(4.0 * DEFAULT_DPI), round(2.5 * DEFAULT_DPI))


@pytest.mark.parametrize("given, written", [("fit_run1.5", "fit_run1.5.svg"), ("fit_run1.5.png", "fit_run1.5.svg"),
                                            ("a.PDF", "a.svg")])
def test_a_format_suffix_is_replaced_and_any_other_kept(tmp_path, given, written):
    (path,) = save_figure(_figure(), tmp_path / given, formats=["SVG"])
    assert path.name == written and path.exists()


def test_formats_in_order_without_repeats(tmp_path):
    paths = save_figure(_figure(), tmp_path / "p", formats=("svg", "png", "svg"))
    assert [p.suffix for p in paths] == [".svg", ".png"]


def test_pdf_and_svg_are_the_same_bytes_for_the_same_figure(tmp_path):
    """No creation date in the PDF, no random ids in the SVG: a regenerated report diffs clean."""
    fig = _figure()
    a = save_figure(fig, tmp_path / "a", formats=("pdf", "svg"))
    b = save_figure(_figure(), tmp_path / "b", formats=("pdf", "svg"))
    for x, y in zip(a, b):
        assert x.read_bytes() == y.read_bytes(), x.suffix


@pytest.mark.parametrize("formats", [("jpg",), (), ("png", "gif"), ("",)])
def test_an_unknown_or_empty_format_is_refused_and_nothing_written(tmp_path, formats):
    with pytest.raises(InputError) as err:
        save_figure(_figure(), tmp_path / "p", formats=formats)
    assert err.value.key == "formats"
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("dpi", [0, -10, float("nan"), float("inf"), MAX_DPI * 2, "many"])
def test_a_bad_resolution_is_refused_and_nothing_written(tmp_path, dpi):
    with pytest.raises(InputError) as err:
        save_figure(_figure(), tmp_path / "p", dpi=dpi)
    assert err.value.key == "dpi"
    assert not list(tmp_path.iterdir())


def test_a_figure_never_replaces_what_is_not_a_regular_file(tmp_path):
    """The atomic writer's rule (workbench/io.py): a folder in the way is named, and kept."""
    (tmp_path / "p.png").mkdir()
    with pytest.raises(InputError, match="regular file"):
        save_figure(_figure(), tmp_path / "p")
    assert (tmp_path / "p.png").is_dir()


def test_formats_listed():
    assert FORMATS == ("png", "pdf", "svg")

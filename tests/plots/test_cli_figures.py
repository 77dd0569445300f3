"""``--format``, ``--dpi`` (every verb that writes figures) and ``--fps``, ``--frames``
(``simulate --animate``): read once (workbench/cli/_common.py), each bad value exit 2 with one
line naming the flag, before anything is computed or written; good values reach the files."""

from __future__ import annotations

import pytest

from tests.plots.conftest import ROOT
from tests.plots.test_save import png_size
from workbench.cli.main import main

SERVO = str(ROOT / "data" / "identification" / "servo_ic3.csv")

BAD = [
    # (verb and its arguments before --out, the bad flags, the flag named)
    (["simulate"], ["--format", "jpg"], "--format"),
    (["simulate"], ["--format", "png,"], "--format"),
    (["simulate"], ["--format", ""], "--format"),
    (["simulate"], ["--dpi", "0"], "--dpi"),
    (["simulate"], ["--dpi", "-72"], "--dpi"),
    (["simulate"], ["--dpi", "nan"], "--dpi"),
    (["simulate"], ["--dpi", "inf"], "--dpi"),
    (["simulate"], ["--dpi", "1e9"], "--dpi"),
    (["simulate"], ["--dpi", "1_0"], "--dpi"),
    (["simulate"], ["--dpi", "high"], "--dpi"),
    (["simulate"], ["--no-plots", "--format", "pdf"], "--format"),  # no figure: the flag would do nothing
    (["simulate"], ["--no-plots", "--dpi", "300"], "--dpi"),
    (["simulate", "thesis-5.2", "--animate"], ["--fps", "0"], "--fps"),
    (["simulate", "thesis-5.2", "--animate"], ["--fps", "-5"], "--fps"),
    (["simulate", "thesis-5.2", "--animate"], ["--fps", "nan"], "--fps"),
    (["simulate", "thesis-5.2", "--animate"], ["--fps", "1000"], "--fps"),
    (["simulate", "thesis-5.2", "--animate"], ["--frames", "0"], "--frames"),
    (["simulate", "thesis-5.2", "--animate"], ["--frames", "2.5"], "--frames"),
    (["simulate", "thesis-5.2", "--animate"], ["--frames", "-3"], "--frames"),
    (["simulate", "thesis-5.2", "--animate"], ["--frames", "1e3"], "--frames"),
    (["simulate", "thesis-5.2", "--animate"], ["--frames", "99999999"], "--frames"),
    (["simulate", "thesis-5.2"], ["--fps", "10"], "--fps"),  # no --animate: no GIF for it to change
    (["simulate", "thesis-5.2"], ["--frames", "10"], "--frames"),
    (["feasibility", "--grid", "--T", "5", "--J", "5"], ["--format", "bmp"], "--format"),
    (["feasibility", "--grid", "--T", "5", "--J", "5"], ["--dpi", "0"], "--dpi"),
    (["feasibility", "--grid", "--T", "5", "--J", "5"], ["--no-plots", "--format", "svg"], "--format"),
]


@pytest.mark.parametrize("verb, flags, named", BAD, ids=[" ".join(f) for _, f, _ in BAD])
def test_a_bad_figure_flag_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys, verb, flags, named):
    out = tmp_path / "out"
    code = main([*verb, "--out", str(out), "--quiet", *flags])
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert f"error: {named}: " in lines[0]
    assert not out.exists() and not list(tmp_path.iterdir())


@pytest.mark.parametrize("flags, named", [(["--report", "{r}", "--format", "tiff"], "--format"),
                                          (["--report", "{r}", "--dpi", "-1"], "--dpi"),
                                          (["--dpi", "300"], "--dpi"),  # no --report: no figure
                                          (["--format", "pdf"], "--format")])
def test_identify_checks_its_figure_flags_before_fitting(tmp_path, capsys, flags, named):
    report = tmp_path / "report"
    code = main(["identify", SERVO, "--quiet", *[f.format(r=report) for f in flags]])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and f"error: {named}: " in err[0], err
    assert not report.exists()


@pytest.mark.slow  # about 2 s or more: the full suite runs it, the fast tier does not
def test_formats_and_dpi_reach_the_files(tmp_path, capsys):
    """``simulate aggregation --format png,svg --dpi 100``: both files of each figure, the PNG at
    100 dpi (trajectories is 7.2 × 5.5 inches), and run.json lists them (a later --force may
    replace them)."""
    import json

    out = tmp_path / "run"
    code = main(["simulate", "aggregation", "--set", "t_final=0.5", "--out", str(out), "--quiet",
                 "--format", "png,svg", "--dpi", "100"])
    capsys.readouterr()
    assert code == 0
    figures = sorted(p.name for p in out.iterdir() if p.suffix in (".png", ".svg", ".pdf"))
    assert figures == ["size.png", "size.svg", "trajectories.png", "trajectories.svg"]
    assert png_size(out / "trajectories.png") == (720, 550)
    recorded = json.loads((out / "run.json").read_text())["files"]
    assert set(figures) <= set(recorded)


def test_the_gif_takes_fps_and_frames_and_shows_progress(tmp_path, capsys):
    """``--animate --fps 10 --frames 3``: a GIF of 3 frames of 100 ms, and progress lines on
    stderr while it is written (stderr is no terminal here: plain lines, the last at 100 %)."""
    from PIL import Image

    out = tmp_path / "run"
    code = main(["simulate", "thesis-5.2", "--set", "t_final=0.3", "--out", str(out), "--no-plots", "--animate",
                 "--fps", "10", "--frames", "3"])
    err = capsys.readouterr().err
    assert code == 0, err
    with Image.open(out / "animation.gif") as gif:
        assert gif.format == "GIF" and gif.n_frames == 3
        assert gif.info["duration"] == 100
        assert gif.size == (600, 660)  # 6 × 6.6 inches at 100 dpi: text at 9-12 pt is readable
    progress = [line for line in err.splitlines() if line.startswith("animation.gif:")]
    assert progress and "100%" in progress[-1] and "(3/3 frames)" in progress[-1], err


@pytest.mark.slow  # about 2 s or more: the full suite runs it, the fast tier does not
def test_the_gif_is_silent_with_quiet(tmp_path, capsys):
    out = tmp_path / "run"
    main(["simulate", "thesis-5.2", "--set", "t_final=0.1", "--out", str(out), "--no-plots", "--animate",
          "--frames", "2", "--quiet"])
    assert "animation.gif" not in capsys.readouterr().err
    assert (out / "animation.gif").exists()

"""Every figure module draws, in the fast tier (issue 20: it covers every module).

The studies that draw these figures are ``slow`` and the CLI tests pass ``--no-plots``, so without
this file ``workbench/plots/classic.py``, ``feasibility.py`` and ``wmr_swarm.py`` would run in no
fast test.  The figures read results and compute nothing: each test gives them a short run
(``t_final`` 0.5 s, interpreted), or rows of a map made up for the purpose (the map figures draw
whatever rows they get), and checks that every file they return is a whole PNG of the size the
figure was made at (``figsize`` × 120 dpi, ``plots._common.save_figure``), with no temporary file
left beside it.
"""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

from workbench.cli.main import main

PNG = b"\x89PNG\r\n\x1a\n"
DPI = 120  # plots._common.save_figure


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) of a PNG, read from its IHDR chunk; fails on anything else."""
    data = Path(path).read_bytes()
    assert data[:8] == PNG and data[12:16] == b"IHDR", path
    assert data[-8:-4] == b"IEND", f"{path}: cut short"
    return struct.unpack(">II", data[16:24])


def check_figures(paths, folder: Path, names) -> None:
    assert sorted(Path(p).name for p in paths) == sorted(names)
    for p in paths:
        assert Path(p).parent == folder
        w, h = png_size(p)
        assert w > 100 and h > 100, (p, w, h)
    assert not [p.name for p in folder.iterdir() if p.name.startswith(".")]  # no temporary file left


def test_classic_run_draws_its_two_figures(tmp_path, capsys):
    """``workbench simulate aggregation`` with plots: trajectories.png and size.png (Chapter 2)."""
    out = tmp_path / "run"
    assert main(["simulate", "aggregation", "--set", "t_final=0.5", "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    pngs = sorted(out.glob("*.png"))
    check_figures(pngs, out, ["trajectories.png", "size.png"])
    assert png_size(out / "trajectories.png") == (6 * DPI, round(5.5 * DPI))
    assert png_size(out / "size.png") == (6 * DPI, round(3.5 * DPI))


def test_wmr_figures_and_the_animation(tmp_path):
    """The robots' figures of Chapter 5 (one WMR's path and inputs, the tracking errors, every
    robot's path; the swarm's own figures are plots/swarm.py's) and animation.gif, 3 frames."""
    from PIL import Image

    import workbench.systems.wmr_swarm as W
    from workbench.config.scenario import read_scenario
    from workbench.plots import wmr_swarm as P

    result = W.simulate(W.load(*read_scenario("thesis-5.2", {"t_final": 0.5})))
    paths = [P.wmr_trajectory(result, 0, tmp_path / "wmr1_trajectory.png"),
             P.wmr_inputs(result, 0, tmp_path / "wmr1_inputs.png"),
             P.wmr_errors(result, tmp_path / "wmr_errors.png"),
             P.all_wmr_trajectories(result, tmp_path / "wmr_trajectories.png")]
    check_figures(paths, tmp_path, ["wmr1_trajectory.png", "wmr1_inputs.png", "wmr_errors.png", "wmr_trajectories.png"])
    assert png_size(tmp_path / "wmr_errors.png") == (6 * DPI, round(3.6 * DPI))
    gif = P.animate(result, tmp_path, max_frames=3)
    assert gif == tmp_path / "animation.gif"
    with Image.open(gif) as image:
        assert image.format == "GIF" and image.n_frames == 3
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]


def _rows():
    """A 2×2 map on the thesis's plane u = 12 + 1.45 T − 0.2 J, and a fifth point out of reach."""
    from workbench.feasibility.point import OK, OUT_OF_REACH, PointResult

    def row(T, J, status=OK):
        u = None if status is OUT_OF_REACH else 12.0 + 1.45 * T - 0.2 * J
        return PointResult(T_des=T, J_des=J, u_sat_min=u, u_sat_min_transient=u, u_lp_steady_max=u and u - 1.0,
                           u_pinv_steady_max=30.0, n_runs=10, status=status, wall_s=0.1,
                           u_sat_robust=u and u + 0.5, n_intervals=1)
    return [row(5.0, 5.0), row(20.0, 5.0), row(5.0, 20.0), row(20.0, 20.0)], row(12.5, 30.0, OUT_OF_REACH)


def test_map_figures_of_a_grid_and_of_scattered_points(tmp_path):
    """surface.png, contour.png and surface_robust.png (Fig. 15) of a full grid, at 7 × 5.2 and
    5.8 × 4.6 inches, and the contour of points that are no grid (one out of reach: the scatter)."""
    from workbench.plots.feasibility import contour, write_map_figures

    plane = {"c0": 12.0, "c1": 1.45, "c2": -0.2, "max_violation": 0.0}
    fit = {"tight": plane, "least_squares": plane, "thesis": plane, "readings": {"u_sat_robust": {"tight": plane}}}
    grid, out_of_reach = _rows()
    paths = write_map_figures(grid, fit, tmp_path)
    check_figures(paths, tmp_path, ["surface.png", "contour.png", "surface_robust.png"])
    assert png_size(tmp_path / "surface.png") == (7 * DPI, round(5.2 * DPI))
    assert png_size(tmp_path / "contour.png") == (round(5.8 * DPI), round(4.6 * DPI))
    scattered = tmp_path / "scattered"  # no grid, one point out of reach
    scattered.mkdir()
    check_figures([contour(grid[:3] + [out_of_reach], scattered / "contour.png")], scattered, ["contour.png"])


@pytest.mark.slow  # a saturated Section 3.5 run (~3 s); the map figures stay fast
def test_section_3_5_run_figures(tmp_path):
    """Figs. 12-14 of a short saturated run (the member's inputs with the two-stage limits, the
    residual ‖Bu − ν‖) and the feasible sets of two scanned points."""
    from workbench.config.scenario import load_scenario
    from workbench.plots.feasibility import feasible_sets, residual, saturated_inputs
    from workbench.simulation import ClosedLoop

    sc = load_scenario("thesis-3.4", {"simulation.t_final": 0.5, "allocation.method": "saturated",
                                      "allocation.u_max": 15.0})
    result = ClosedLoop(sc).run()
    paths = [saturated_inputs(result, tmp_path / "inputs.png", agent=2, bounds=[(0.0, 0.5, 15.0)]),
             residual(result, tmp_path / "residual.png")]

    def probe(U, ok, source="scan"):
        return {"U": U, "feasible": ok, "t_violation": None if ok else 0.3, "u_used": U, "source": source}
    scans = {"T=5, J=5": {"steady": [probe(8.0, False), probe(8.5, True), probe(9.0, False), probe(9.5, True),
                                     probe(200.0, True, "witness")],
                          "transient": [probe(17.0, False), probe(18.0, True)]},
             "T=20, J=5": {"steady": [probe(30.0, True)], "transient": []}}
    paths.append(feasible_sets(scans, tmp_path / "sets.png"))
    check_figures(paths, tmp_path, ["inputs.png", "residual.png", "sets.png"])
    assert png_size(tmp_path / "inputs.png") == (round(6.4 * DPI), round(3.4 * DPI))
    assert png_size(tmp_path / "sets.png") == (10 * DPI, round((1.9 * 2 + 0.6) * DPI))


@pytest.mark.parametrize("bad", [b"", PNG + b"\x00" * 30])
def test_png_check_refuses_what_is_no_whole_png(tmp_path, bad):
    """The check above can fail: an empty file and a cut PNG are refused."""
    p = tmp_path / "x.png"
    p.write_bytes(bad)
    with pytest.raises(AssertionError):
        png_size(p)

"""Every figure module draws and its writer saves whole files, in the fast tier (issue 20: it
covers every module); every legend lies outside the data (issue 21).

The studies that draw these figures are ``slow`` and most CLI tests pass ``--no-plots``, so
without this file ``workbench/plots/classic.py``, ``feasibility.py`` and ``wmr_swarm.py`` would run
in no fast test.  The figures read results and compute nothing: each test gives them a short run
(tests/plots/conftest.py), or rows of a map made up for the purpose, and checks that every file
a writer returns is a whole PNG of the size the figure was made at (``figsize`` × ``dpi``: the
constrained layout keeps the size), with no temporary file left beside it.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.plots.conftest import MAP_FIT, map_rows, scans
from tests.plots.test_save import PNG, png_size
from workbench.plots import DEFAULT_DPI, save_figure

DPI = 80  # small files: the size check holds at any resolution


def check_figures(paths, folder: Path, names) -> None:
    assert sorted(Path(p).name for p in paths) == sorted(names)
    for p in paths:
        assert Path(p).parent == folder
        w, h = png_size(p)
        assert w > 100 and h > 100, (p, w, h)
    assert not [p.name for p in folder.iterdir() if p.name.startswith(".")]  # no temporary file left


def test_classic_run_draws_its_two_figures(tmp_path, classic_results):
    """Chapter 2's writer: trajectories.png and size.png at their figure sizes."""
    from workbench.plots.classic import figures

    paths = figures(classic_results["aggregation"], tmp_path, dpi=DPI)
    check_figures(paths, tmp_path, ["trajectories.png", "size.png"])
    assert png_size(tmp_path / "trajectories.png") == (round(7.2 * DPI), round(5.5 * DPI))
    assert png_size(tmp_path / "size.png") == (round(7.4 * DPI), round(3.5 * DPI))


@pytest.mark.slow  # twelve files drawn (~8 s on 2 shared cores); the writer's figures are checked undrawn in
# test_convention.py, and save_figure's formats in test_save.py
def test_swarm_figures_in_two_formats(tmp_path, swarm_result):
    """The energetic swarm's six figures (Figs. 1-5, 12-13), PNG and PDF each."""
    from workbench.plots.swarm import all_figures

    r, sc = swarm_result
    paths = all_figures(r, tmp_path, bound=sc.allocation.bound_at, formats=("png", "pdf"), dpi=DPI)
    stems = ["trajectories", "size", "centre", "temperature", "potential", "inputs"]
    assert [p.name for p in paths] == [f"{s}.{f}" for s in stems for f in ("png", "pdf")]
    check_figures([p for p in paths if p.suffix == ".png"], tmp_path, [f"{s}.png" for s in stems])
    assert all(p.read_bytes().startswith(b"%PDF-") for p in paths if p.suffix == ".pdf")
    assert png_size(tmp_path / "centre.png") == (round(7.0 * DPI), round(4.4 * DPI))


@pytest.mark.slow  # eleven figures drawn (~8 s); test_the_animation_alone below is the fast sibling
def test_wmr_figures(tmp_path, wmr_result):
    """The robots' figures of Chapter 5 (one WMR's path and inputs, the tracking errors, every
    robot's path) and the swarm layer's (plots/swarm.py's), as the writer saves them."""
    from workbench.plots import wmr_swarm as P

    paths = P.figures(wmr_result, tmp_path, dpi=DPI)
    robots = ["wmr1_trajectory.png", "wmr_other_trajectory.png", "wmr1_inputs.png", "wmr_errors.png",
              "wmr_trajectories.png"]
    swarm = ["trajectories.png", "size.png", "centre.png", "temperature.png", "potential.png", "inputs.png"]
    check_figures(paths, tmp_path, swarm + robots)
    assert png_size(tmp_path / "wmr_errors.png") == (round(7.2 * DPI), round(3.6 * DPI))
    assert png_size(tmp_path / "wmr_trajectories.png") == (round(3.4 * 3 * DPI), round((3.3 * 2 + 0.4) * DPI))


def test_the_animation_alone(tmp_path, wmr_result):
    """animation.gif of 3 frames, its size and fonts, with a progress callback per frame."""
    from PIL import Image

    from workbench.plots import wmr_swarm as P

    calls = []
    gif = P.animate(wmr_result, tmp_path, max_frames=3, progress=lambda done, total: calls.append((done, total)))
    assert gif == tmp_path / "animation.gif"
    assert calls == [(1, 3), (2, 3), (3, 3)]
    with Image.open(gif) as image:
        assert image.format == "GIF" and image.n_frames == 3
        assert image.size == (round(P.GIF_DPI * 6.0), round(P.GIF_DPI * 6.6))
    assert min(P.GIF_FONTS.values()) >= 9  # points at 100 dpi: at least 12 pixels
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]


@pytest.mark.slow  # over 3 s: the full suite runs it, the fast tier does not
def test_map_figures_of_a_grid_and_of_scattered_points(tmp_path):
    """surface.png, contour.png and surface_robust.png (Fig. 15) of a full grid, and the contour
    of points that are no grid (one out of reach: the scatter)."""
    from workbench.plots.feasibility import contour, write_map_figures

    grid, out_of_reach = map_rows()
    paths = write_map_figures(grid, MAP_FIT, tmp_path, dpi=DPI)
    check_figures(paths, tmp_path, ["surface.png", "contour.png", "surface_robust.png"])
    assert png_size(tmp_path / "surface.png") == (round(8.4 * DPI), round(5.2 * DPI))
    assert png_size(tmp_path / "contour.png") == (round(5.8 * DPI), round(4.6 * DPI))
    scattered = tmp_path / "scattered"  # no grid, one point out of reach
    scattered.mkdir()
    check_figures(save_figure(contour(grid[:3] + [out_of_reach]), scattered / "contour.png", dpi=DPI), scattered,
                  ["contour.png"])


def _legends(fig):
    """(axes, legend) of every axes legend in ``fig``."""
    return [(ax, ax.get_legend()) for ax in fig.axes if ax.get_legend() is not None]


@pytest.mark.slow  # over 3 s: the full suite runs it, the fast tier does not
def test_every_legend_lies_outside_the_data(swarm_result, classic_results, wmr_result):
    """After a layout pass, no axes' legend overlaps that axes' data area (issue 21: legends
    covered the trajectories), and every legend is inside the figure (the layout made room)."""
    from workbench.plots import classic, feasibility, swarm, wmr_swarm

    r, sc = swarm_result
    rows, out = map_rows()
    figures = {"trajectories": swarm.trajectories(r), "inputs": swarm.inputs(r, bound=sc.allocation.bound_at),
               "classic trajectories": classic.trajectories(classic_results["aggregation"]),
               "wmr_trajectory": wmr_swarm.wmr_trajectory(wmr_result, 0),
               "contour": feasibility.contour(rows + [out]), "feasible sets": feasibility.feasible_sets(scans())}
    for name, fig in figures.items():
        fig.draw_without_rendering()
        legends = _legends(fig)
        assert legends, name
        page = fig.bbox
        for ax, legend in legends:
            box, data = legend.get_window_extent(), ax.get_window_extent()
            assert not box.overlaps(data), f"{name}: legend over the data of {ax.get_title() or ax}"
            assert page.x0 - 1 <= box.x0 and box.x1 <= page.x1 + 1 and page.y0 - 1 <= box.y0, name


def test_the_bound_of_fig_12_has_one_legend_entry(swarm_result):
    """Two-stage limits (Fig. 14) are two segments of ±U, one entry "bound ±U (146)"; the swarm's
    inputs figure labels its bound line too."""
    from workbench.plots import feasibility, swarm

    r, sc = swarm_result
    fig = feasibility.saturated_inputs(r, bounds=[(0.0, 0.15, 20.0), (0.15, 0.3, 15.0)])
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert labels.count("bound ±U (146)") == 1
    labels = swarm.inputs(r, bound=sc.allocation.bound_at).axes[0].get_legend_handles_labels()[1]
    assert "bound ±U (146)" in labels


def test_default_resolution_is_for_print():
    assert DEFAULT_DPI == 200


@pytest.mark.slow  # a saturated Section 3.5 run (~3 s); the map figures stay fast
def test_section_3_5_run_figures(tmp_path):
    """Figs. 12-14 of a short saturated run (the member's inputs with the two-stage limits, the
    residual ‖Bu − ν‖) and the feasible sets of two scanned points, as the study saves them."""
    from workbench.config.scenario import load_scenario
    from workbench.plots.feasibility import feasible_sets, residual, saturated_inputs
    from workbench.systems.closed_loop import ClosedLoop

    sc = load_scenario("thesis-3.4", {"simulation.t_final": 0.5, "allocation.method": "saturated",
                                      "allocation.u_max": 15.0})
    result = ClosedLoop(sc).run()
    paths = save_figure(saturated_inputs(result, agent=2, bounds=[(0.0, 0.5, 15.0)]), tmp_path / "inputs.png",
                        dpi=DPI)
    paths += save_figure(residual(result), tmp_path / "residual.png", dpi=DPI)
    paths += save_figure(feasible_sets(scans()), tmp_path / "sets.png", dpi=DPI)
    check_figures(paths, tmp_path, ["inputs.png", "residual.png", "sets.png"])
    assert png_size(tmp_path / "inputs.png") == (round(7.6 * DPI), round(3.4 * DPI))
    assert png_size(tmp_path / "sets.png") == (round(11.5 * DPI), round((2.1 * 2 + 0.6) * DPI))


@pytest.mark.parametrize("bad", [b"", PNG + b"\x00" * 30])
def test_png_check_refuses_what_is_no_whole_png(tmp_path, bad):
    """The check above can fail: an empty file and a cut PNG are refused."""
    p = tmp_path / "x.png"
    p.write_bytes(bad)
    with pytest.raises(AssertionError):
        png_size(p)

"""Progress inside a grid point (issue 21): ``compute_point(..., progress=)`` reports the probes
done and planned, and the grid shows them as the bar's note (``Progress.note``).

The point is test_point_fast.py's short one: thesis-3.4, (T, J) = (5, 5), ``t_final`` = 0.4 s,
resolution 5, tolerance 1, computed in this process (about a second a method).
"""

import io

import pytest

from workbench.config.scenario import load_scenario
from workbench.config.settings import Compile
from workbench.feasibility import FeasibilitySettings, compute_point
from workbench.feasibility.settings import Method
from workbench.progress import Progress


@pytest.fixture(scope="module")
def reports():
    sc = load_scenario("thesis-3.4", {"simulation.t_final": 0.4})
    out = {}
    for method in (Method.SCAN, Method.BISECTION):
        calls = []
        settings = FeasibilitySettings.from_scenario(sc, method=method, resolution=5.0, tolerance=1.0,
                                                     compile=Compile.NONE)  # fast tier: no JIT build
        result = compute_point(settings, 5.0, 5.0, progress=lambda d, p, note: calls.append((d, p, note)))
        out[method] = (result, calls)
    return out


@pytest.mark.parametrize("method", [Method.SCAN, Method.BISECTION])
def test_probes_done_never_pass_planned_and_end_equal(reports, method):
    result, calls = reports[method]
    assert calls, "no progress reported"
    done = [d for d, _, _ in calls]
    planned = [p for _, p, _ in calls]
    assert all(0 <= d <= p for d, p in zip(done, planned))
    assert done == sorted(done) and planned == sorted(planned)  # counts only grow
    assert done[-1] == planned[-1] > 0  # every planned probe ran


def test_the_scan_counts_each_of_its_runs(reports):
    """The scan's probes are its closed-loop runs: the count ends at ``n_runs`` (both windows)."""
    result, calls = reports[Method.SCAN]
    assert calls[-1][0] == result.n_runs


def test_the_bisection_counts_at_least_its_steady_probes(reports):
    """``n_runs`` of a bisection counts its steady-window probes; the progress also counts the
    transient window's."""
    result, calls = reports[Method.BISECTION]
    assert calls[-1][0] >= result.n_runs


def test_note_in_a_log_is_rate_limited_unless_forced():
    """Not on a terminal: the first note is a line, the next ones wait for ``log_interval``, a
    forced note (a JIT build) is always a line; the position does not move."""
    stream = io.StringIO()
    bar = Progress(3, "feasibility", unit=" points", stream=stream, log_interval=3600)
    bar.note("T=5 J=5: probes 0/10 planned")
    bar.note("T=5 J=5: probes 5/10 planned")
    bar.note("T=5 J=5: compiling step once", force=True)
    lines = stream.getvalue().splitlines()
    assert len(lines) == 2 and "probes 0/10" in lines[0] and "compiling step once" in lines[1]
    assert bar.done == 0
    quiet = io.StringIO()
    Progress(3, "x", stream=quiet, enabled=False).note("anything", force=True)
    assert quiet.getvalue() == ""

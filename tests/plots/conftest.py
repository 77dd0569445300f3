"""Short results to draw (interpreted runs of well under a second of simulated time, made once per
module), and the checks every figure of the workbench must pass: labelled axes with units.

The figures read results and compute nothing, so a 0.3 s run draws every line a 20 s run draws;
the map figures get rows made up for the purpose, the identification figures the measured data
of ``data/identification`` with made-up predictions.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]

#: a unit in brackets: ``[m]``, ``[m²/s²]``, ``[-]`` for a pure number (workbench/plots/_common.py)
UNIT = re.compile(r"\[[^\]]+\]")


def unlabelled(fig) -> list[str]:
    """What is wrong with the axis labels of ``fig``, one line each (empty: all good).

    Every visible axes has a y label and an x label (or shares its x axis with an axes that has
    one: stacked panels label the bottom one), a 3D axes a z label too, a colour bar its long
    axis; every label holds a unit in brackets."""
    problems = []
    for k, ax in enumerate(fig.axes):
        if not ax.get_visible():
            continue
        title = ax.get_title() or f"axes {k}"
        if ax.get_label() == "<colorbar>":
            labels = {"colour bar": ax.get_ylabel() or ax.get_xlabel()}
        else:
            xlabel = ax.get_xlabel() or next((s.get_xlabel() for s in ax.get_shared_x_axes().get_siblings(ax)
                                              if s is not ax and s.get_xlabel()), "")
            labels = {"x": xlabel, "y": ax.get_ylabel()}
            if getattr(ax, "name", "") == "3d":
                labels["z"] = ax.get_zlabel()
        for axis, label in labels.items():
            if not label:
                problems.append(f"{title}: no {axis} label")
            elif not UNIT.search(label):
                problems.append(f"{title}: {axis} label {label!r} has no unit in brackets")
    return problems


@pytest.fixture(scope="module")
def swarm_result():
    """thesis-3.4 for 0.3 s with the saturated allocation (146) at ±15 (the bound line drawn)."""
    from workbench.config.scenario import load_scenario
    from workbench.systems.closed_loop import ClosedLoop

    sc = load_scenario("thesis-3.4", {"simulation.t_final": 0.3, "allocation.method": "saturated",
                                      "allocation.u_max": 15.0})
    return ClosedLoop(sc).run(), sc


@pytest.fixture(scope="module")
def classic_results():
    """Chapter 2: aggregation (the ball of the bound) and formation (its error panel), 0.5 s."""
    from workbench.config.scenario import read_scenario
    from workbench.systems import classic as K

    return {name: K.ClassicLoop(K.load(*read_scenario(name, {"t_final": 0.5}))).run()
            for name in ("aggregation", "formation")}


@pytest.fixture(scope="module")
def wmr_result():
    """thesis-5.2 (six robots) for 0.5 s."""
    import workbench.systems.wmr_swarm as W
    from workbench.config.scenario import read_scenario

    return W.simulate(W.load(*read_scenario("thesis-5.2", {"t_final": 0.5})))


def map_rows():
    """A 2×2 map on the thesis's plane u = 12 + 1.45 T − 0.2 J, and a fifth point out of reach."""
    from workbench.feasibility.point import OK, OUT_OF_REACH, PointResult

    def row(T, J, status=OK):
        u = None if status is OUT_OF_REACH else 12.0 + 1.45 * T - 0.2 * J
        return PointResult(T_des=T, J_des=J, u_sat_min=u, u_sat_min_transient=u, u_lp_steady_max=u and u - 1.0,
                           u_pinv_steady_max=30.0, n_runs=10, status=status, wall_s=0.1,
                           u_sat_robust=u and u + 0.5, n_intervals=1)
    return [row(5.0, 5.0), row(20.0, 5.0), row(5.0, 20.0), row(20.0, 20.0)], row(12.5, 30.0, OUT_OF_REACH)


PLANE = {"c0": 12.0, "c1": 1.45, "c2": -0.2, "max_violation": 0.0}
MAP_FIT = {"tight": PLANE, "least_squares": PLANE, "thesis": PLANE, "readings": {"u_sat_robust": {"tight": PLANE}}}


def scans():
    """Two points' scans of U (``points/T_J.csv`` rows), a witness far above left out."""
    def probe(U, ok, source="scan"):
        return {"U": U, "feasible": ok, "t_violation": None if ok else 0.3, "u_used": U, "source": source}
    return {"T=5, J=5": {"steady": [probe(8.0, False), probe(8.5, True), probe(9.0, False), probe(9.5, True),
                                    probe(200.0, True, "witness")],
                         "transient": [probe(17.0, False), probe(18.0, True)]},
            "T=20, J=5": {"steady": [probe(30.0, True)], "transient": []}}


@pytest.fixture(scope="module")
def servo_data():
    """The servo file's experiments (angle), with predictions 0.01 rad off (made up: figures fit nothing)."""
    from workbench.identification import load_data

    data = load_data(ROOT / "data" / "identification" / "servo_multi.csv")
    return data, {e.name: e.y + 0.01 * np.sin(e.t) for e in data.experiments}


@pytest.fixture(scope="module")
def wmr_data():
    """The WMR file's experiments (x, y, theta), with made-up predictions."""
    from workbench.identification import load_data

    data = load_data(ROOT / "data" / "identification" / "wmr_multi.csv")
    return data, {e.name: e.y + 0.01 for e in data.experiments}

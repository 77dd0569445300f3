"""The Dask path (a distributed.LocalCluster) gives the same numbers as the local process pool.

Tiny closed loop (``simulation.t_final`` = 3 s, tolerance 0.5): the point is that the two
executors run the same code, not the numbers themselves.
"""

import pytest

distributed = pytest.importorskip("distributed")

from workbench.config.scenario import load_scenario
from workbench.config.settings import Compile  # noqa: E402
from workbench.feasibility import FeasibilitySettings, run_grid  # noqa: E402


@pytest.mark.slow  # two JIT maps, one on a Dask cluster
def test_dask_equals_local(tmp_path):
    settings = FeasibilitySettings.from_scenario(load_scenario("thesis-3.4", {"simulation.t_final": 3.0}),
                                                 tolerance=0.5, resolution=0.5, compile=Compile.JIT)
    grid = ([5.0, 20.0], [5.0, 20.0])
    local = run_grid(settings, *grid, tmp_path / "local", workers=2, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
        dask = run_grid(settings, *grid, tmp_path / "dask", scheduler=cl.scheduler_address, progress=False)
    assert len(local.results) == len(dask.results) == 4
    for a, b in zip(local.results, dask.results):
        for key in ("T_des", "J_des", "u_sat_min", "u_sat_min_transient", "u_lp_steady_max", "u_pinv_steady_max",
                    "n_runs", "status"):
            va, vb = getattr(a, key), getattr(b, key)
            if isinstance(va, str) or va is None:
                assert va == vb, key
            else:
                assert va == pytest.approx(vb, rel=1e-9), key
    assert local.fit["tight"] == pytest.approx(dask.fit["tight"], rel=1e-9)

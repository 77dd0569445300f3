"""Fixtures of the study tests.

- :func:`study` imports ``studies/<name>.py`` as the module ``studies.<name>`` (the repository
  root is on ``sys.path``): a study's jobs are top-level functions pickled by reference, so the
  workers of a local pool (spawned, with this process's ``sys.path``) must be able to import
  the module that defines them.
- :func:`dask_scheduler` is the address of a Dask ``LocalCluster`` (in-process: one worker, one
  thread) for the module's tests; skipped without ``dask[distributed]`` (an extra).
- :func:`assert_same_csvs` checks that two report folders hold the same CSVs to 1e-12.
"""

from __future__ import annotations

import importlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

#: columns that are wall-clock times (differ between any two runs)
TIMES = frozenset({"seconds", "wall_time_s", "wall_s", "setup_s"})


def load_study(name: str):
    return importlib.import_module(f"studies.{name}")


@pytest.fixture
def study():
    return load_study


@pytest.fixture(scope="module")
def dask_scheduler():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=":0") as cluster:
        yield cluster.scheduler_address


def assert_same_csvs(a: Path, b: Path, sort: dict | None = None) -> int:
    """Every CSV under ``a`` has its twin under ``b`` with the same columns and rows, numbers equal
    to 1e-12 (times left out); returns how many files were compared.  ``sort``: files whose rows
    are in the order the runs finished (a feasibility map's ``feasibility.csv``, a durable log), by
    relative path, with the columns to sort them by first."""
    files = sorted(p.relative_to(a) for p in Path(a).rglob("*.csv"))
    assert files == sorted(p.relative_to(b) for p in Path(b).rglob("*.csv"))
    for f in files:
        x, y = pd.read_csv(a / f), pd.read_csv(b / f)
        if f.as_posix() in (sort or {}):
            by = sort[f.as_posix()]
            x, y = (t.sort_values(by, ignore_index=True) for t in (x, y))
        assert list(x.columns) == list(y.columns) and len(x) == len(y), f
        for c in x.columns:
            if c in TIMES:
                continue
            u, v = x[c], y[c]
            if pd.api.types.is_numeric_dtype(u) and pd.api.types.is_numeric_dtype(v):
                np.testing.assert_allclose(u.to_numpy(float), v.to_numpy(float), rtol=1e-12, atol=1e-12,
                                           err_msg=f"{f}: {c}")
            else:
                assert u.fillna("").astype(str).tolist() == v.fillna("").astype(str).tolist(), f"{f}: {c}"
    return len(files)

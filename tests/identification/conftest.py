"""Shared fixtures: data files generated once per session with known truth."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.identification import generate, make_geometry
from workbench.io import atomic_write_csv

GEOM = dict(wheel_radius=0.033, axle_length=0.12)


@pytest.fixture(scope="session")
def geometry():
    return make_geometry(**GEOM)


@pytest.fixture(scope="session")
def files(tmp_path_factory, geometry):
    d = tmp_path_factory.mktemp("ident")
    out = {}

    def put(name, frame):
        atomic_write_csv(d / f"{name}.csv", frame)
        out[name] = d / f"{name}.csv"

    put("servo_multi", generate("servo", ["servo-multi"], noise=0.01, seed=11))
    put("servo_pair", generate("servo", ["IC1", "IC2"], noise=0.01, seed=12))
    put("servo_ic3", generate("servo", ["IC3"], noise=0.01, seed=13))
    put("servo_fast", generate("servo", ["servo-multi"], noise=0.002, seed=14, rate=200.0, duration=8.0,
                               output="omega"))
    put("wmr_multi", generate("wmr", ["wmr-multi"], noise=0.005, noise_theta=0.01, seed=15, geometry=geometry,
                              wrap=True))
    put("wmr_ic6", generate("wmr", ["IC6"], noise=0.005, noise_theta=0.01, seed=16, geometry=geometry))
    # an "independent-looking" servo file: other truth, 30 Hz, irregular sampling, unequal lengths,
    # omega-free angle data, step at t = 0 for one experiment
    rng = np.random.default_rng(17)
    f = generate("servo", ["step:0.4", "step:-0.25", "step:0.12"], {"a1": 150.0, "a2": 6.0, "a3": 0.8},
                 noise=0.005, seed=18, rate=30.0, duration=10.0, wrap=True)
    # drop 15 % of the frames, but never the row where the held input changes (that would move the step)
    change = f.groupby("experiment")["U"].diff().fillna(1.0).to_numpy() != 0
    keep = (rng.random(len(f)) > 0.15) | change
    f = f[keep]
    f = f[~((f["experiment"] == "step:0.12") & (f["t"] > 8.0))]
    put("servo_irregular", f)
    return out

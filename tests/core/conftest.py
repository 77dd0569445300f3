import numpy as np
import pytest

from workbench.models.interaction import Gaussian, InversePower
from workbench.models.swarm import SwarmModel


@pytest.fixture(params=[2, 3], ids=["n2", "n3"])
def n(request):
    return request.param


def random_swarm(n: int, M: int, seed: int):
    """A random heterogeneous swarm: states, agent parameters and A, B."""
    rng = np.random.default_rng(seed)
    x = rng.normal(scale=3.0, size=(n, M))
    v = rng.normal(scale=2.0, size=(n, M))
    agent = {
        "m": rng.uniform(0.5, 2.0, M),
        "h": rng.uniform(0.5, 2.0, M) * rng.choice([-1, 1], M),
        "b": rng.uniform(0.0, 2.0, M),
        "omega_bar": rng.uniform(0.5, 2.0, M),
        "omega_tilde": rng.uniform(0.5, 2.0, M),
        "alpha": rng.uniform(0.5, 2.0, M),
    }
    return x, v, agent, {"A": rng.uniform(0.1, 1.0), "B": rng.uniform(0.1, 1.0)}


@pytest.fixture
def make_model():
    def make(n, M, family="inverse-power"):
        return SwarmModel(n, M, InversePower() if family == "inverse-power" else Gaussian())

    return make

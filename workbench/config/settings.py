"""Enumerations shared by settings and by the layers that act on them."""

from __future__ import annotations

from enum import Enum


class Switching(str, Enum):
    """The switching function φ of the sliding-mode reaching law (Section 3.2)."""

    SIGN = "sgn"  # (107), (118), (128)
    SATURATION = "sat"  # boundary layer (112), (122), (131)


class AllocationMethod(str, Enum):
    """How the n+2 virtual inputs are turned into n·M actual inputs."""

    PSEUDO_INVERSE = "pinv"  # (145)
    SATURATED = "saturated"  # (146)


class QPSolver(str, Enum):
    """Solver behind the saturated allocation (146)."""

    QPOASES = "qpoases"
    IPOPT = "ipopt"


class Integrator(str, Enum):
    """Fixed-step integration strategy of the simulator."""

    RK4 = "rk4"
    EULER = "euler"

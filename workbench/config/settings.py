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

    DUAL = "dual"  # the structured dual solver, inside the compiled step (default)
    QPOASES = "qpoases"  # reference path: CasADi conic, stepping in Python
    IPOPT = "ipopt"  # reference path, through CasADi's nlpsol conic plugin


class AllocationStrategy(str, Enum):
    """What the engine's step does to turn ν into u (:mod:`workbench.simulation.engine`)."""

    NONE = "none"  # a plant without an allocator (Chapter 2's models)
    PINV = "pinv"  # (145), symbolic, inside the step
    DUAL = "dual"  # (146) by the structured dual solver, symbolic, inside the step
    QPOASES = "qpoases"  # (146) by qpOASES, in Python at each step (reference)
    IPOPT = "ipopt"  # (146) by IPOPT, in Python at each step (reference)

    @classmethod
    def of(cls, method: "AllocationMethod", solver: QPSolver) -> "AllocationStrategy":
        if method is AllocationMethod.PSEUDO_INVERSE:
            return cls.PINV
        return cls(solver.value)


class Integrator(str, Enum):
    """Fixed-step integration strategy of the simulator."""

    RK4 = "rk4"
    EULER = "euler"


class Compile(str, Enum):
    """How the engine's step Functions run (``simulation.compile``, ``--jit``)."""

    NONE = "none"  # CasADi's virtual machine (interpreted)
    JIT = "jit"  # C code compiled once with the machine's compiler, cached on disk

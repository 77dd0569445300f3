"""Enumerations shared by settings and by the layers that act on them."""

from __future__ import annotations

from enum import Enum


class ModelKind(str, Enum):
    """The model kind a scenario file names (``kind = "..."``; its module: :data:`workbench.systems.KINDS`)."""

    ENERGETIC_SWARM = "energetic-swarm"  # Chapter 3 (the default)
    AGGREGATION = "aggregation"  # Section 2.1 A-B, (1)-(22)
    FORAGING = "foraging"  # Section 2.1 D, (35)-(41)
    FORMATION = "formation"  # Section 2.1 C, (23)-(34)
    WMR_SWARM = "wmr-swarm"  # Chapter 5: the two-layer WMR swarm


class Switching(str, Enum):
    """The switching function φ of the sliding-mode reaching law (Section 3.2)."""

    SIGN = "sgn"  # (107), (118), (128)
    SATURATION = "sat"  # boundary layer (112), (122), (131)


class InteractionKind(str, Enum):
    """The g_a, g_r family of (92) (``interaction.family``; the functions are in
    :data:`workbench.models.interaction.FAMILIES`, keyed by these values)."""

    INVERSE_POWER = "inverse-power"  # parameters A, B (Section 3.4)
    GAUSSIAN = "gaussian"  # parameters a, b, c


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


#: a run of at least this many steps compiles its step cold under ``Compile.AUTO``
#: (:func:`workbench.simulation.jit_policy.resolve`): the build then costs less than the interpreted
#: run would.  Measured
#: 2026-12-24 on thesis-3.4 (2-core AMD EPYC): the pinv step interpreted 15 µs a step against a
#: 2 s cold build (even at 130 000 steps), the saturated dual step 55 µs against 8.5 s (even at
#: 155 000); both a build's and a step's cost scale with the step's graph, so the break-even is about a
#: number of steps, whatever the swarm
JIT_PAYS_STEPS = 200_000


class Compile(str, Enum):
    """How the engine's step Functions run (``simulation.compile``, ``--jit``, ``--no-jit``).

    ``AUTO`` (the default) compiles where it pays: a feasibility map, a study's sweep and every
    batch of runs compile (cold the first time, from the cache afterwards); one simulation uses
    the compiled step when the cache holds it already, and compiles it cold only when the run is
    long enough that the build pays for itself (:data:`JIT_PAYS_STEPS`
    steps); without a C compiler, the interpreter (with one warning where it would have
    compiled).  :func:`workbench.simulation.jit_policy.resolve` decides."""

    NONE = "none"  # CasADi's virtual machine (interpreted)
    JIT = "jit"  # C code compiled once with the machine's compiler, cached on disk
    AUTO = "auto"  # JIT where it pays (see above); for the engine: compiled if cached, else interpreted

"""Frozen settings of a feasibility map (Section 3.5)."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from enum import Enum

import numpy as np

from workbench.config.settings import Compile
from workbench.errors import InputError

#: defaults of the issue / the thesis domain (147)-(148)
DEFAULT_SPEC = "5:20:7"
DEFAULT_SCENARIO = "thesis-3.4"  # ERRATA 8
DEFAULT_U_UPPER = 200.0
DEFAULT_TOLERANCE = 0.1  # the bisection's (today's map definition)
DEFAULT_SCAN_TOLERANCE = 0.025  # a scan boundary is refined to this (one bisection step inside δ = 0.05)
DEFAULT_RESOLUTION = 0.05
DEFAULT_RESIDUAL_TOLERANCE = 1e-6
#: the finest bisection tolerance, relative to u_upper (about 30 steps)
MIN_RELATIVE_TOLERANCE = 1e-9


class Method(str, Enum):
    """How a point's least bound is searched."""

    SCAN = "scan"  # every U at resolution δ, boundaries refined (the certificate)
    BISECTION = "bisection"  # one bisection per window (assumes monotonicity)


@dataclass(frozen=True)
class BoundShape:
    """The bounds at scan value U: ``U·lower ≤ u ≤ U·upper``, per input (N entries; lower ≤ 0 ≤
    upper, not both 0).  The default ``lower = -1, upper = 1`` is the symmetric ±U of the thesis;
    another shape gives asymmetric (u_min ≠ −u_max) or per-agent bounds (146)."""

    lower: tuple[float, ...] | None = None
    upper: tuple[float, ...] | None = None

    def arrays(self, N: int) -> tuple[np.ndarray, np.ndarray]:
        lo = -np.ones(N) if self.lower is None else _broadcast(self.lower, N, "--shape-lower")
        hi = np.ones(N) if self.upper is None else _broadcast(self.upper, N, "--shape-upper")
        if np.any(lo > 0) or np.any(hi < 0) or np.any((lo == 0) & (hi == 0)):
            raise InputError("--shape-lower", "need lower ≤ 0 ≤ upper per input, not both 0")
        return lo, hi

    @property
    def symmetric(self) -> bool:
        return self.lower is None and self.upper is None

    def scale(self, N: int) -> float:
        """c = max_i max(|lower_i|, upper_i): the box at U lies inside ±c·U (so U < u_lp/c fails
        wherever u_lp binds: the floor of a shaped scan is the LP floor divided by c)."""
        lo, hi = self.arrays(N)
        return float(max(np.abs(lo).max(), hi.max()))


def _broadcast(values, N: int, key: str) -> np.ndarray:
    """A scalar, N values (one per input) or N/2 values (one per agent, both axes of the plane)."""
    a = np.asarray(values, float).reshape(-1)
    if a.size == 1:
        return np.full(N, a[0])
    if a.size == N:
        return a
    if N % 2 == 0 and a.size == N // 2:
        return np.repeat(a, 2)
    raise InputError(key, f"give 1, {N // 2} (per agent) or {N} (per input) values, got {a.size}")


@dataclass(frozen=True)
class FeasibilitySettings:
    """What every grid point is computed with.

    Attributes
    ----------
    scenario_json : str
        The scenario's raw tables as JSON (picklable, so a Dask worker on another machine can
        rebuild the scenario without the file).  T_des and J_des are replaced per point;
        ``allocation.method`` is forced to ``saturated``.
    scenario_name : str
    u_upper : float
        Largest bound searched (``--u-upper``); a point infeasible even there is out of reach.
    tolerance : float
        Bisection tolerance on U (absolute; 0.1 for ``bisection``), or the width to which a
        scan's boundaries are refined (0.025 for ``scan``: one bisection step inside δ).
    residual_tolerance : float
        A step meets ν when ‖Bu − ν‖ ≤ residual_tolerance · ‖ν‖ (1e-6 by the issue).
    transient_bound : float or None
        The allowed bound for t < steady_state_start while the steady window is searched;
        None means ``u_upper``.
    compile : Compile
        ``JIT`` compiles each worker's step Function (cached on disk, shared by every point).
    method : Method
        ``SCAN`` (default) or ``BISECTION``.
    resolution : float
        δ of the scan.
    t_settle : float
        The transient reading leaves [0, t_settle) out: that settling window runs at the allowed
        bound, and U applies on [t_settle, t_ss).
    shape : BoundShape
        Per-input bounds at scan value U (default ±U).
    """

    scenario_json: str
    scenario_name: str
    u_upper: float = DEFAULT_U_UPPER
    tolerance: float | None = None
    residual_tolerance: float = DEFAULT_RESIDUAL_TOLERANCE
    transient_bound: float | None = None
    compile: Compile = Compile.NONE
    method: Method = Method.SCAN
    resolution: float = DEFAULT_RESOLUTION
    t_settle: float = 0.0
    shape: BoundShape = BoundShape()

    def __post_init__(self):
        object.__setattr__(self, "method", Method(self.method))
        if self.tolerance is None:
            object.__setattr__(self, "tolerance", DEFAULT_SCAN_TOLERANCE if self.method is Method.SCAN
                               else DEFAULT_TOLERANCE)
        for key, v in (("--u-upper", self.u_upper), ("--tolerance", self.tolerance),
                       ("residual_tolerance", self.residual_tolerance)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(key, f"must be a finite number > 0, got {v!r}")
        if self.tolerance < MIN_RELATIVE_TOLERANCE * self.u_upper:
            raise InputError("--tolerance", f"{self.tolerance:g} asks for more than "
                                            f"{math.ceil(math.log2(1 / MIN_RELATIVE_TOLERANCE))} bisection steps on "
                                            f"[0, {self.u_upper:g}]; at least {MIN_RELATIVE_TOLERANCE * self.u_upper:g}")
        if self.method is Method.BISECTION and (self.t_settle > 0 or not self.shape.symmetric):
            raise InputError("--method", "--t-settle and bound shapes need --method scan")
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise InputError("--resolution", f"must be a finite number > 0, got {self.resolution!r}")
        if not (math.isfinite(self.t_settle) and self.t_settle >= 0):
            raise InputError("--t-settle", f"must be a finite number >= 0, got {self.t_settle!r}")
        if self.transient_bound is not None and not (math.isfinite(self.transient_bound) and self.transient_bound > 0):
            raise InputError("--u-transient", f"must be a finite number > 0, got {self.transient_bound!r}")

    @property
    def allowed_transient_bound(self) -> float:
        return self.u_upper if self.transient_bound is None else self.transient_bound

    @property
    def scenario_raw(self) -> dict:
        return json.loads(self.scenario_json)

    def identity(self) -> dict:
        """Everything that makes results comparable (written to ``settings.json``)."""
        d = asdict(self)
        d["scenario"] = json.loads(d.pop("scenario_json"))
        d["method"] = self.method.value
        d["shape"] = {"lower": None if self.shape.lower is None else list(self.shape.lower),
                      "upper": None if self.shape.upper is None else list(self.shape.upper)}
        d.pop("compile")  # how the step runs does not change the numbers
        return d

    @classmethod
    def from_scenario(cls, scenario, **kw) -> "FeasibilitySettings":
        return cls(scenario_json=json.dumps(scenario.raw, sort_keys=True), scenario_name=scenario.name, **kw)

"""Frozen settings of a feasibility map (Section 3.5)."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from enum import Enum

import numpy as np

from workbench.config import validate as V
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
#: most values the scan of one window may sweep (its worst case, a sweep of [0, --u-upper] at
#: --resolution: 4000 at the defaults); each value is a closed-loop run of the batch, held in memory
MAX_SCAN_VALUES = 20_000


class Method(str, Enum):
    """How a point's least bound is searched."""

    SCAN = "scan"  # every U at resolution δ, boundaries refined (the certificate)
    BISECTION = "bisection"  # one bisection per window (assumes monotonicity)


@dataclass(frozen=True)
class BoundShape:
    """The bounds at scan value U: ``U·lower ≤ u ≤ U·upper``, per input (N = n·M entries; lower ≤ 0
    ≤ upper, not both 0).  The default ``lower = -1, upper = 1`` is the symmetric ±U of the thesis;
    another shape gives asymmetric (u_min ≠ −u_max) or per-agent bounds (146).  Values are given
    as 1, M (per agent) or N (per input) numbers (:func:`workbench.config.validate.per_input`).
    ``key`` names where the shape came from, for errors."""

    lower: tuple[float, ...] | None = None
    upper: tuple[float, ...] | None = None
    key: str = "--shape-lower"

    def arrays(self, N: int, n: int = 2) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) per input for N inputs of agents with n axes each."""
        M = max(1, N // n)
        lo = -np.ones(N) if self.lower is None else np.asarray(V.per_input(list(self.lower), self._key("lower"), M, n))
        hi = np.ones(N) if self.upper is None else np.asarray(V.per_input(list(self.upper), self._key("upper"), M, n))
        if np.any(lo > 0) or np.any(hi < 0) or np.any((lo == 0) & (hi == 0)):
            raise InputError(self.key, "need lower ≤ 0 ≤ upper per input, not both 0 (the scan scales the box by U)")
        return lo, hi

    def _key(self, which: str) -> str:
        if self.key.startswith("--"):
            return f"--shape-{which}"
        return "allocation.u_min" if which == "lower" else "allocation.u_max"

    @classmethod
    def of_allocation(cls, alloc, N: int, n: int) -> "BoundShape | None":
        """The shape of a scenario's per-input box (``allocation.u_min`` / an array ``u_max``):
        the box divided by its largest magnitude c, so that the scan value U = c gives the file's
        box.  None when the scenario gives no per-input box (its scalar u_max is what the scan varies)."""
        if not alloc.shaped:
            return None
        lo, hi = alloc.box(N)
        c = float(max(np.abs(lo).max(), np.abs(hi).max()))
        if not c > 0:
            raise InputError("allocation.u_max", "the box is {0}: nothing to scale")
        shape = cls(tuple(float(v) for v in lo / c), tuple(float(v) for v in hi / c), key="allocation.u_min")
        shape.arrays(N, n)  # lower ≤ 0 ≤ upper
        return shape

    def same_as(self, other: "BoundShape", N: int, n: int) -> bool:
        """Whether two shapes give the same boxes up to the scale of U (rtol 1e-12)."""
        a, b = self.arrays(N, n), other.arrays(N, n)
        ca_, cb = max(np.abs(a[0]).max(), a[1].max()), max(np.abs(b[0]).max(), b[1].max())
        return all(np.allclose(x / ca_, y / cb, rtol=1e-12, atol=0) for x, y in zip(a, b))

    @property
    def symmetric(self) -> bool:
        return self.lower is None and self.upper is None

    def scale(self, N: int, n: int = 2) -> float:
        """c = max_i max(|lower_i|, upper_i): the box at U lies inside ±c·U (so U < u_lp/c fails
        wherever u_lp binds: the floor of a shaped scan is the LP floor divided by c)."""
        lo, hi = self.arrays(N, n)
        return float(max(np.abs(lo).max(), hi.max()))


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
        ``AUTO`` (default) and ``JIT`` compile each worker's step Function (cached on disk, shared
        by every point; ``AUTO`` runs interpreted without a C compiler, with one warning:
        :func:`workbench.simulation.jit_policy.resolve`); ``NONE`` interprets (``--no-jit``).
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
    compile: Compile = Compile.AUTO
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
        if self.tolerance >= self.u_upper:
            raise InputError("--tolerance", f"{self.tolerance:g} is not below --u-upper = {self.u_upper:g}: the search "
                                            "would end before its first step")
        if not (isinstance(self.resolution, (int, float)) and math.isfinite(self.resolution) and self.resolution > 0):
            raise InputError("--resolution", f"must be a finite number > 0, got {self.resolution!r}")
        if self.method is Method.SCAN:
            if self.resolution > self.u_upper:
                raise InputError("--resolution", f"{self.resolution:g} is over --u-upper = {self.u_upper:g}: the scan "
                                                 "would run one value")
            sweep = self.sweep_values
            if sweep > MAX_SCAN_VALUES:
                raise InputError("--resolution", f"{self.resolution:g} asks for up to {sweep:.3g} closed-loop runs a "
                                                 f"window ([0, {self.u_upper:g}] in steps of {self.resolution:g}; about "
                                                 f"{self.probes_per_point:.3g} a point); at most {MAX_SCAN_VALUES} a "
                                                 f"window: a --resolution of at least "
                                                 f"{self.u_upper / MAX_SCAN_VALUES:.3g} (or a smaller --u-upper)")
        if not (math.isfinite(self.t_settle) and self.t_settle >= 0):
            raise InputError("--t-settle", f"must be a finite number >= 0, got {self.t_settle!r}")
        if self.transient_bound is not None and not (math.isfinite(self.transient_bound) and self.transient_bound > 0):
            raise InputError("--u-transient", f"must be a finite number > 0, got {self.transient_bound!r}")
        if self.transient_bound is not None and self.transient_bound > self.u_upper:
            raise InputError("--u-transient", f"{self.transient_bound:g} is over --u-upper = {self.u_upper:g}: the "
                                              "transient's allowed bound lies within the range searched")

    @property
    def sweep_values(self) -> float:
        """The most values the scan of one window sweeps: [0, u_upper] at the resolution (its
        worst case; a real scan sweeps [floor, top] only)."""
        ratio = self.u_upper / self.resolution
        return math.ceil(ratio - 1e-9) if math.isfinite(ratio) else math.inf

    @property
    def probes_per_point(self) -> float:
        """An upper estimate of the closed-loop runs one grid point makes, both windows.

        Scan: per window the sweep (:attr:`sweep_values`), the run at ``u_upper`` and two
        boundaries refined from δ to the tolerance (log2(δ/tol) runs each).  Bisection: per
        window the two ends and log2(u_upper/tol) midpoints."""
        if self.method is Method.BISECTION:
            return 2 * (2 + math.ceil(math.log2(max(2.0, self.u_upper / self.tolerance))))
        refine = math.ceil(math.log2(self.resolution / self.tolerance)) if self.tolerance < self.resolution else 0
        return 2 * (1 + self.sweep_values + 2 * refine)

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
        return comparable(d)

    @classmethod
    def from_scenario(cls, scenario, shape: BoundShape | None = None, **kw) -> "FeasibilitySettings":
        """Settings for a scenario.  The bound shape is the CLI's (``shape``) or the scenario's
        per-input box (``allocation.u_min`` / an array ``allocation.u_max``, :meth:`BoundShape.of_allocation`);
        both given and not the same boxes up to scale is a contradiction (an input error)."""
        N, n = scenario.dimension * scenario.M, scenario.dimension
        given = shape if shape is not None and not shape.symmetric else None
        if given is not None:
            given.arrays(N, n)
        file_shape = BoundShape.of_allocation(scenario.allocation, N, n)
        if given is not None and file_shape is not None and not given.same_as(file_shape, N, n):
            raise InputError("--shape-lower", "--shape-lower/--shape-upper contradict the scenario's per-input box "
                                              "(allocation.u_min / allocation.u_max); give one of them")
        chosen = given or file_shape or BoundShape()
        if chosen is file_shape and file_shape is not None:
            lo, hi = file_shape.arrays(N, n)
            if np.all(lo == -1) and np.all(hi == 1):
                chosen = BoundShape()  # the file's box is a uniform ±u_max: the thesis's symmetric shape
        t_ss = scenario.simulation.steady_state_start
        t_settle = kw.get("t_settle", 0.0)
        if isinstance(t_settle, (int, float)) and math.isfinite(t_settle) and t_settle >= t_ss > 0:
            raise InputError("--t-settle", f"{t_settle:g} leaves no transient window: it must be below the steady "
                                           f"window's start t_ss = {t_ss:g} s")
        return cls(scenario_json=json.dumps(scenario.raw, sort_keys=True), scenario_name=scenario.name,
                   shape=chosen, **kw)


def comparable(identity: dict) -> dict:
    """A settings document (:meth:`FeasibilitySettings.identity`, or a ``settings.json`` read back)
    without how the step runs -- the settings' ``compile`` and the scenario's
    ``simulation.compile`` -- which does not change the numbers: a map computed interpreted
    resumes compiled, and one written before ``auto`` was the default resumes too."""
    d = json.loads(json.dumps(identity))
    d.pop("compile", None)
    scenario = d.get("scenario")
    if isinstance(scenario, dict) and isinstance(scenario.get("simulation"), dict):
        scenario["simulation"].pop("compile", None)
    return d

"""Frozen settings of a feasibility map (Section 3.5)."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass

from workbench.config.settings import Compile
from workbench.errors import InputError

#: defaults of the issue / the thesis domain (147)-(148)
DEFAULT_SPEC = "5:20:7"
DEFAULT_SCENARIO = "thesis-3.4"  # ERRATA 8
DEFAULT_U_UPPER = 200.0
DEFAULT_TOLERANCE = 0.1
DEFAULT_RESIDUAL_TOLERANCE = 1e-6
#: the finest bisection tolerance, relative to u_upper (about 30 steps)
MIN_RELATIVE_TOLERANCE = 1e-9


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
        Bisection tolerance on U (absolute; 0.1 by the issue).
    residual_tolerance : float
        A step meets ν when ‖Bu − ν‖ ≤ residual_tolerance · ‖ν‖ (1e-6 by the issue).
    transient_bound : float or None
        The allowed bound for t < steady_state_start while the steady window is searched;
        None means ``u_upper``.
    compile : Compile
        ``JIT`` compiles each worker's step Function (cached on disk, shared by every point).
    """

    scenario_json: str
    scenario_name: str
    u_upper: float = DEFAULT_U_UPPER
    tolerance: float = DEFAULT_TOLERANCE
    residual_tolerance: float = DEFAULT_RESIDUAL_TOLERANCE
    transient_bound: float | None = None
    compile: Compile = Compile.NONE

    def __post_init__(self):
        for key, v in (("--u-upper", self.u_upper), ("--tolerance", self.tolerance),
                       ("residual_tolerance", self.residual_tolerance)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(key, f"must be a finite number > 0, got {v!r}")
        if self.tolerance < MIN_RELATIVE_TOLERANCE * self.u_upper:
            raise InputError("--tolerance", f"{self.tolerance:g} asks for more than "
                                            f"{math.ceil(math.log2(1 / MIN_RELATIVE_TOLERANCE))} bisection steps on "
                                            f"[0, {self.u_upper:g}]; at least {MIN_RELATIVE_TOLERANCE * self.u_upper:g}")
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
        d.pop("compile")  # how the step runs does not change the numbers
        return d

    @classmethod
    def from_scenario(cls, scenario, **kw) -> "FeasibilitySettings":
        return cls(scenario_json=json.dumps(scenario.raw, sort_keys=True), scenario_name=scenario.name, **kw)

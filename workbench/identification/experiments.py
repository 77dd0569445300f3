"""The thesis's identification experiments and default parameters (Chapter 4).

* Table 1: IC#1 ``U = 0.5 V`` and IC#2 ``U = -0.5 V`` for ``t > 5 s`` (servo on the bench);
* Table 5: IC#3 ``U = 0.5 sin t`` for ``t > 5 s`` (servo validation);
* Tables 6, 7, 10: IC#4 ``(U_R, U_L) = (0.5, 0.5)``, IC#5 ``(0.5, -0.5)``, IC#6 ``(0.3, 0.5)``
  for ``t > 5 s`` on the WMR, with the initial poses of Tables 6 and 7 (Table 10 gives none:
  IC#6 starts at the origin);
* default parameters: Table 4 (servo, right or left motor) and Table 9 (WMR).

Inputs are zero for ``t <= 5`` and the step for ``t > 5``, as the tables print.  Beyond the
thesis, ``step:A`` (servo) / ``step:A_R,A_L`` (WMR) and ``sine:A`` define more experiments (named
``step:A`` / ``step:A_R/A_L`` in the data), and
the presets ``servo-multi`` / ``wmr-multi`` add input amplitudes so that a1 and a3 can be
separated (ERRATA 11: a +/-0.5 V pair cannot).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from workbench.errors import InputError
from workbench.identification.data import MAX_INPUT, MAX_TIME
from workbench.identification.options import Model

#: Table 4 (servo, right and left motors) and Table 9 (motors on the WMR)
DEFAULT_PARAMETERS = {
    Model.SERVO: {"right": {"a1": 329.2818, "a2": 12.0678, "a3": -1.6637},
              "left": {"a1": 239.6265, "a2": 8.0310, "a3": -4.51115}},
    Model.WMR: {"a1_R": 23.15147, "a2_R": 0.72736, "a3_R": -0.1642,
            "a1_L": 30.4327, "a2_L": 0.9131, "a3_L": -0.79022},
}

STEP_TIME = 5.0  # s, Tables 1, 5, 6, 7, 10: "t <= 5: U = 0"


@dataclass(frozen=True)
class InputPlan:
    """What every experiment's plan has: a name and a model, and (keywords) the initial pose
    (WMR) and where it comes from.  The plans are :class:`ExperimentDef` and :class:`Schedule`."""

    name: str
    model: Model
    pose0: tuple = field(default=(0.0, 0.0, 0.0), kw_only=True)
    source: str = field(default="", kw_only=True)

    def __post_init__(self):
        object.__setattr__(self, "model", Model.parse(self.model))


@dataclass(frozen=True)
class ExperimentDef(InputPlan):
    """An input schedule: ``kind`` step or sine, amplitudes per input, initial pose (WMR)."""

    kind: str
    amplitudes: tuple

    def inputs(self, t: np.ndarray) -> np.ndarray:
        """Input samples (nu, N) at times ``t``; zero for ``t <= 5``."""
        on = (t > STEP_TIME).astype(float)
        shape = np.sin(t) if self.kind == "sine" else np.ones_like(t)
        return np.vstack([a * on * shape for a in self.amplitudes])


EXPERIMENTS = {
    "IC1": ExperimentDef("IC1", Model.SERVO, "step", (0.5,), source="Table 1"),
    "IC2": ExperimentDef("IC2", Model.SERVO, "step", (-0.5,), source="Table 1"),
    "IC3": ExperimentDef("IC3", Model.SERVO, "sine", (0.5,), source="Table 5"),
    "IC4": ExperimentDef("IC4", Model.WMR, "step", (0.5, 0.5), pose0=(0.511, 0.3747, 0.7184), source="Table 6"),
    "IC5": ExperimentDef("IC5", Model.WMR, "step", (0.5, -0.5), pose0=(1.3545, 0.7871, -0.4444), source="Table 7"),
    "IC6": ExperimentDef("IC6", Model.WMR, "step", (0.3, 0.5), source="Table 10 (pose not given)"),
}

#: named experiment sets; ``*-multi`` give three or more input amplitudes per motor
PRESETS = {
    "servo-multi": ("IC1", "IC2", "step:0.3", "step:-0.15"),
    "wmr-multi": ("IC4", "IC5", "step:0.3,0.5", "step:-0.2,0.35"),
}


def parse_experiment(spec: str, model: Model) -> ExperimentDef:
    """Turn ``IC1`` / ``step:0.3`` / ``step:0.3,0.5`` / ``sine:0.5`` into an :class:`ExperimentDef`."""
    model = Model.parse(model)
    nu = 1 if model == Model.SERVO else 2
    key = spec.strip()
    if key.upper().replace("#", "") in EXPERIMENTS:
        e = EXPERIMENTS[key.upper().replace("#", "")]
        if e.model != model:
            raise InputError("--experiment", f"{e.name} is a {e.model.value} experiment ({e.source}), not "
                                             f"{model.value}")
        return e
    kind, _, amps = key.partition(":")
    if kind not in ("step", "sine") or not amps:
        raise InputError("--experiment", f"unknown experiment {spec!r}; use IC1-IC3 (servo), IC4-IC6 (wmr), "
                         f"a preset ({', '.join(PRESETS)}), step:A[,A_L] or sine:A[,A_L]")
    try:
        values = tuple(float(a) for a in amps.split(","))
    except ValueError:
        raise InputError("--experiment", f"amplitudes in {spec!r} must be numbers") from None
    if not all(np.isfinite(values)):
        raise InputError("--experiment", f"amplitudes in {spec!r} must be finite numbers")
    if max(map(abs, values)) > MAX_INPUT:
        raise InputError("--experiment", f"amplitudes in {spec!r} must lie within +/-{MAX_INPUT:g} V")
    if len(values) != nu:
        raise InputError("--experiment", f"{spec!r} needs {nu} amplitude(s) for a {model.value}")
    if not any(values):
        raise InputError("--experiment", f"{spec!r} has zero input throughout")
    return ExperimentDef(f"{kind}:{'/'.join(f'{v:g}' for v in values)}", model, kind, values)


@dataclass(frozen=True)
class Schedule(InputPlan):
    """A piecewise-constant input schedule (``workbench design-experiment``, ``--schedule FILE``):
    level ``levels[j]`` (one value per input) is held on ``[times[j], times[j+1])``; the last time
    ends the schedule.  Experiments from a schedule start from rest at the origin."""

    times: tuple
    levels: tuple

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def inputs(self, t: np.ndarray) -> np.ndarray:
        """Held input samples (nu, N) at times ``t``."""
        j = np.clip(np.searchsorted(np.asarray(self.times), t, side="right") - 1, 0, len(self.levels) - 1)
        return np.asarray(self.levels, float)[j].T

    def rows(self) -> list:
        """``[[t, U...], ...]``, the last row ``[duration, 0...]`` (input off at the end)."""
        nu = len(self.levels[0])
        return [[float(t), *map(float, lv)] for t, lv in zip(self.times[:-1], self.levels)] + \
            [[self.duration] + [0.0] * nu]


SCHEDULE_COLUMNS = {Model.SERVO: ("U",), Model.WMR: ("U_R", "U_L")}


def load_schedule(path, model: Model) -> Schedule:
    """Read a schedule CSV (``t,U`` or ``t,U_R,U_L``; the last row ends it)."""
    model = Model.parse(model)
    from pathlib import Path

    import pandas as pd

    from workbench.identification.data import read_csv_text
    from workbench.readers import read_text

    path = Path(path)
    key = str(path)
    frame = read_csv_text(read_text(path, key, what="schedule file"), key)
    need = ("t",) + SCHEDULE_COLUMNS[model]
    for c in need:
        if c not in frame.columns:
            raise InputError(c, f"missing column in {key}; a {model.value} schedule has columns {', '.join(need)}")
    if len(set(frame.columns)) != len(frame.columns):
        raise InputError(key, "duplicate column names")
    vals = {}
    for c in need:
        v = pd.to_numeric(frame[c].str.strip(), errors="coerce").to_numpy(float)
        bad = ~np.isfinite(v)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(c, f"{frame[c].iloc[i]!r} in row {i + 2} of {key} is not a finite number")
        vals[c] = v
    t = vals["t"]
    if t.size < 2:
        raise InputError(key, "a schedule needs at least two rows (the last one ends it)")
    if abs(t[0]) > 1e-12:
        raise InputError("t", f"a schedule starts at t = 0, got {t[0]:g}")
    if np.any(np.diff(t) <= 0):
        k = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise InputError("t", f"time is not strictly increasing in {key} (row {k + 3})")
    if t[-1] > MAX_TIME:
        raise InputError("t", f"t = {t[-1]:g} s in row {t.size + 1} of {key}: a schedule ends by {MAX_TIME:g} s")
    levels = np.column_stack([vals[c] for c in SCHEDULE_COLUMNS[model]])[:-1]
    if levels.size and np.abs(levels).max() > MAX_INPUT:
        i, j = np.unravel_index(int(np.argmax(np.abs(levels))), levels.shape)
        raise InputError(SCHEDULE_COLUMNS[model][j], f"{levels[i, j]:g} V in row {i + 2} of {key} is beyond the "
                         f"input cap +/-{MAX_INPUT:g} V")
    if not np.any(levels):
        raise InputError(SCHEDULE_COLUMNS[model][0], "the schedule's input is zero throughout")
    return Schedule(f"schedule:{path.stem}", model, tuple(map(float, t)), tuple(map(tuple, levels)),
                    source=key)


def expand(specs, model: Model) -> list:
    """Expand presets and parse every experiment spec (a :class:`Schedule` passes through)."""
    out = []
    for s in specs:
        if isinstance(s, (Schedule, ExperimentDef)):
            out.append(s)
            continue
        for item in PRESETS.get(s, (s,)):
            out.append(parse_experiment(item, model))
    names = [e.name for e in out]
    if len(set(names)) != len(names):
        raise InputError("--experiment", f"experiment names repeat: {names}")
    return out

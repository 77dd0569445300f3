"""Loading and validating identification data (servo and WMR CSV files).

Servo files have columns ``t`` (s), ``U`` (V) and ``angle`` (rad) or ``omega`` (rad/s); WMR files
have ``t, U_R, U_L, x, y, theta``.  An optional ``experiment`` column labels experiments, each
with its own time axis, starting from rest.  Inputs are zero-order held (ERRATA conventions).
Every problem a user can cause raises :class:`~workbench.errors.InputError` naming the column,
row or value.  Rows with a missing value (empty, ``NaN``, ``NA``) are dropped with a warning that
gives their count; a cell that is present but not a number is an error.
"""

from __future__ import annotations

import difflib
import io
import math
from workbench._toml import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from workbench.errors import InputError

SERVO_INPUTS = ("U",)
WMR_INPUTS = ("U_R", "U_L")
WMR_OUTPUTS = ("x", "y", "theta")
MIN_SAMPLES = 10
_MISSING = {"", "nan", "na", "n/a", "null", "none"}


@dataclass(frozen=True)
class Geometry:
    """WMR geometry: wheel radii ``R_R``, ``R_L`` and axle length ``L`` (m); never defaulted."""

    R_R: float
    R_L: float
    L: float

    def as_list(self) -> list[float]:
        return [self.R_R, self.R_L, self.L]

    def to_dict(self) -> dict:
        return {"R_R": self.R_R, "R_L": self.R_L, "L": self.L}


@dataclass(frozen=True)
class Experiment:
    """One experiment: sample times ``t`` (N,), inputs ``u`` (nu, N), outputs ``y`` (ny, N)."""

    name: str
    t: np.ndarray
    u: np.ndarray
    y: np.ndarray

    @property
    def n(self) -> int:
        return int(self.t.size)

    @property
    def dt(self) -> np.ndarray:
        """Hold intervals ``t[k+1]-t[k]``; the last sample repeats the previous interval."""
        d = np.diff(self.t)
        return np.append(d, d[-1])


@dataclass(frozen=True)
class Dataset:
    """A validated data file: ``model`` is ``servo`` or ``wmr``; ``output`` is ``angle``,
    ``omega`` or ``pose``."""

    model: str
    output: str
    input_names: tuple
    output_names: tuple
    experiments: tuple
    warnings: tuple = ()
    source: str = ""

    @property
    def n_samples(self) -> int:
        return sum(e.n for e in self.experiments)

    def subset(self, names) -> "Dataset":
        exps = tuple(e for e in self.experiments if e.name in set(names))
        return Dataset(self.model, self.output, self.input_names, self.output_names, exps,
                       self.warnings, self.source)


def make_geometry(wheel_radius=None, wheel_radius_right=None, wheel_radius_left=None,
                  axle_length=None, toml_file=None) -> Geometry:
    """Build a :class:`Geometry` from options or a TOML file (keys ``wheel_radius`` or
    ``wheel_radius_right``/``wheel_radius_left``, and ``axle_length``; optionally in a
    ``[geometry]`` table).  Options given explicitly override the file."""
    values = {}
    if toml_file is not None:
        try:
            doc = tomllib.loads(Path(toml_file).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise InputError(str(toml_file), "geometry file not found") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise InputError(str(toml_file), f"not a valid TOML file ({exc})") from None
        doc = doc.get("geometry", doc)
        known = {"wheel_radius", "wheel_radius_right", "wheel_radius_left", "axle_length"}
        for k, v in doc.items():
            if k not in known:
                raise InputError(k, f"unknown geometry key in {toml_file}; expected one of {sorted(known)}")
            values[k] = v
    given = {"wheel_radius": wheel_radius, "wheel_radius_right": wheel_radius_right,
             "wheel_radius_left": wheel_radius_left, "axle_length": axle_length}
    values.update({k: v for k, v in given.items() if v is not None})
    rr = values.get("wheel_radius_right", values.get("wheel_radius"))
    rl = values.get("wheel_radius_left", values.get("wheel_radius"))
    if rr is None or rl is None or values.get("axle_length") is None:
        missing = [n for n, v in (("--wheel-radius-right", rr), ("--wheel-radius-left", rl),
                                  ("--axle-length", values.get("axle_length"))) if v is None]
        raise InputError("geometry", "a WMR needs its wheel radii and axle length: give --wheel-radius "
                         "(or --wheel-radius-right/--wheel-radius-left) and --axle-length, or --geometry "
                         f"FILE.toml (missing: {', '.join(missing)})")
    out = []
    for name, v in (("wheel_radius_right", rr), ("wheel_radius_left", rl), ("axle_length", values["axle_length"])):
        try:
            f = float(v)
        except (TypeError, ValueError):
            raise InputError(name, f"{v!r} is not a number") from None
        if not math.isfinite(f) or f <= 0:
            raise InputError(name, f"must be a positive length in metres, got {v!r}")
        out.append(f)
    return Geometry(*out)


_ALIASES = {"t": ("time", "time_s", "t_s", "timestamp", "T"), "U": ("u", "voltage", "V", "input"),
            "angle": ("phi", "theta", "position", "pos"), "omega": ("w", "speed", "velocity"),
            "theta": ("angle", "heading", "psi", "phi")}


def _suggest(name: str, columns) -> str:
    for alias in _ALIASES.get(name, ()):
        for c in columns:
            if c == alias or c.lower() == alias.lower():
                return f"; did you mean {c!r}? (rename it to {name!r})"
    lower = {c.lower(): c for c in columns}
    if name.lower() in lower:
        return f"; did you mean {lower[name.lower()]!r}? (names are case-sensitive)"
    close = difflib.get_close_matches(name, list(columns), n=1, cutoff=0.5)
    return f"; did you mean {close[0]!r}?" if close else ""


def _numeric(frame: pd.DataFrame, col: str) -> np.ndarray:
    raw = frame[col]
    values = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=float)
    missing = raw.str.strip().str.lower().isin(_MISSING).to_numpy()
    bad = np.isnan(values) & ~missing
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(col, f"non-numeric value {raw.iloc[i]!r} in row {frame.index[i] + 2} of the file (header is row 1)")
    inf = np.isinf(values)
    if inf.any():
        i = int(np.flatnonzero(inf)[0])
        raise InputError(col, f"non-finite value {raw.iloc[i]!r} in row {frame.index[i] + 2}")
    return values


def _header(text: str):
    """The header's column names as written (stripped), before pandas renames duplicates."""
    import csv

    for line in text.splitlines():
        line = line.split("#")[0]
        if line.strip():
            return [c.strip() for c in next(csv.reader([line]), [])]
    return None


def load_data(path, model: str | None = None, output: str | None = None) -> Dataset:
    """Read and validate an identification CSV.

    Parameters
    ----------
    path : str or path-like
        The CSV file.
    model : {"servo", "wmr", None}
        ``None`` detects the model from the columns (WMR if any of ``U_R, U_L, x, y, theta``).
    output : {"angle", "omega", None}
        Servo measurement to fit; ``None`` uses ``angle`` when present, else ``omega``.

    Returns
    -------
    Dataset
        Experiments in file order; angles (``angle``, ``theta``) are unwrapped per experiment.

    Raises
    ------
    InputError
        For missing/misnamed columns, non-numeric cells, time not strictly increasing within an
        experiment, fewer than 10 samples, an input zero throughout.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(str(path), "is a directory, not a data file")
    try:
        text = path.read_bytes().decode("utf-8")
        frame = pd.read_csv(io.StringIO(text), dtype=str, keep_default_na=False, skipinitialspace=True,
                            comment="#")
    except FileNotFoundError:
        raise InputError(str(path), "data file not found") from None
    except UnicodeDecodeError as exc:
        raise InputError(str(path), f"is not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, ValueError, OverflowError) as exc:
        raise InputError(str(path), f"cannot be read as CSV ({(str(exc).splitlines() or [''])[0]})") from None
    except OSError as exc:
        raise InputError(str(path), f"cannot be read ({exc.strerror or exc})") from None
    frame.columns = [str(c).strip() for c in frame.columns]
    cols = list(frame.columns)
    seen = set()
    cols_raw = _header(text)
    if cols_raw is not None and len(cols_raw) == len(cols):
        cols_check = cols_raw
    else:
        cols_check = cols
    for c in cols_check:
        if c in seen:
            raise InputError(c, "duplicate column (after stripping whitespace); every column name must be unique")
        seen.add(c)
    seen = set()
    for c in cols:
        if c in seen:
            raise InputError(c, "duplicate column (after stripping whitespace); every column name must be unique")
        seen.add(c)
    if model is None:
        model = "wmr" if any(c in cols for c in WMR_INPUTS + WMR_OUTPUTS) else "servo"
    if model not in ("servo", "wmr"):
        raise InputError("model", f"unknown model {model!r}; expected 'servo' or 'wmr'")
    if model == "servo":
        if output is None:
            output = "angle" if "angle" in cols else "omega"
        if output not in ("angle", "omega"):
            raise InputError("output", f"unknown servo output {output!r}; expected 'angle' or 'omega'")
        inputs, outputs = SERVO_INPUTS, (output,)
        need_text = "servo data needs columns t, U and angle (or omega)"
    else:
        output = "pose"
        inputs, outputs = WMR_INPUTS, WMR_OUTPUTS
        need_text = "WMR data needs columns t, U_R, U_L, x, y, theta"
    for c in ("t",) + inputs + outputs:
        if c not in cols:
            raise InputError(c, f"missing column; {need_text} (found: {', '.join(cols) or 'none'})"
                             f"{_suggest(c, cols)}")
    if frame.empty:
        raise InputError(str(path), "no data rows")
    used = ("t",) + inputs + outputs
    values = {c: _numeric(frame, c) for c in used}
    labels = (frame["experiment"].str.strip().to_numpy() if "experiment" in cols
              else np.full(len(frame), "1", dtype=object))
    nan_rows = np.zeros(len(frame), bool)
    for c in used:
        nan_rows |= np.isnan(values[c])
    if "experiment" in cols:
        nan_rows |= np.array([lab == "" for lab in labels])
    warnings = []
    if nan_rows.any():
        rows = (frame.index[nan_rows] + 2).tolist()
        shown = ", ".join(map(str, rows[:5])) + (", ..." if len(rows) > 5 else "")
        warnings.append(f"dropped {int(nan_rows.sum())} row(s) with missing values (rows {shown})")
    keep = ~nan_rows
    rownum = frame.index.to_numpy() + 2
    experiments = []
    codes, order = pd.factorize(pd.Series(labels[keep], dtype=object), sort=False)
    if not len(order):
        raise InputError(str(path), "no complete data rows")
    from workbench.identification.options import MAX_EXPERIMENTS

    if len(order) > MAX_EXPERIMENTS:
        raise InputError("experiment", f"{len(order)} experiment labels; at most {MAX_EXPERIMENTS} are supported "
                         f"(each brings its own nuisance parameters and fit)")
    kept = np.flatnonzero(keep)
    groups = np.split(kept[np.argsort(codes, kind="stable")], np.cumsum(np.bincount(codes))[:-1])
    for name, rows in zip(order, groups):
        sel = rows
        t = values["t"][sel]
        label = f"experiment {name!r}" if "experiment" in cols else "the file"
        if t.size < MIN_SAMPLES:
            raise InputError("experiment" if "experiment" in cols else "t",
                             f"{label} has {t.size} sample(s); at least {MIN_SAMPLES} are needed")
        d = np.diff(t)
        if (d <= 0).any():
            k = int(np.flatnonzero(d <= 0)[0])
            r = rownum[sel]
            hint = "" if "experiment" in cols else "; label experiments with an 'experiment' column"
            raise InputError("t", f"time is not strictly increasing in {label}: t={t[k + 1]:g} in row "
                             f"{r[k + 1]} follows t={t[k]:g} in row {r[k]}{hint}")
        u = np.vstack([values[c][sel] for c in inputs])
        y = np.vstack([values[c][sel] for c in outputs])
        for i, c in enumerate(outputs):
            # unwrap only what a camera wrapped: values within [-pi, pi] (continuous data are left
            # alone, so a mis-detected frame cannot shift every later sample by 2 pi)
            if c in ("angle", "theta") and np.all(np.abs(y[i]) <= np.pi + 1e-9):
                y[i] = np.unwrap(y[i])
        if model == "servo" and not np.any(u[0]):
            raise InputError("U", f"input is zero throughout {label}: it carries no information about a1, a2, a3")
        if model == "wmr" and not np.any(u):
            raise InputError("U_R", f"U_R and U_L are zero throughout {label}: it carries no information")
        experiments.append(Experiment(str(name), t, u, y))
    for i, c in enumerate(inputs):
        if not any(np.any(e.u[i]) for e in experiments):
            raise InputError(c, "input is zero throughout the file: its wheel's parameters cannot be identified")
    return Dataset(model, output, inputs, outputs, tuple(experiments), tuple(warnings), str(path))

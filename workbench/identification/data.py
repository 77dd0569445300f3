"""Loading and validating identification data (servo and WMR CSV files).

Servo files have columns ``t`` (s), ``U`` (V) and ``angle`` (rad) or ``omega`` (rad/s); WMR files
have ``t, U_R, U_L, x, y, theta``.  An optional ``experiment`` column labels experiments, each
with its own time axis, starting from rest.  Inputs are zero-order held (ERRATA conventions).
Every problem a user can cause raises :class:`~workbench.errors.InputError` naming the column,
row or value.  Rows with a missing value (empty, ``NaN``, ``NA``) are dropped with a warning that
gives their count; a cell that is present but not a number is an error.

Files are read through :mod:`workbench.readers` (regular files only, size cap, UTF-8); the
contents are bounded by :data:`MIN_SAMPLE_INTERVAL`, :data:`MAX_TIME`, :data:`MAX_INPUT`,
:data:`MAX_OUTPUT` and, for the geometry, :data:`MIN_LENGTH`/:data:`MAX_LENGTH` (see
``docs/identification.md``, "Input limits").
"""

from __future__ import annotations

import difflib
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from workbench.errors import InputError
from workbench.identification.options import Model

SERVO_INPUTS = ("U",)
WMR_INPUTS = ("U_R", "U_L")
WMR_OUTPUTS = ("x", "y", "theta")
MIN_SAMPLES = 10
#: supported range of a wheel radius or axle length (m): 0.1 mm to 100 m
MIN_LENGTH, MAX_LENGTH = 1e-4, 100.0
#: shortest sample interval accepted (s): a 1 MHz camera; closer samples are a unit or clock error
MIN_SAMPLE_INTERVAL = 1e-6
#: latest sample time accepted (s), about 116 days
MAX_TIME = 1e7
#: largest input magnitude accepted in a data file (V); also the cap of generate-data's inputs
MAX_INPUT = 100.0
#: largest measurement magnitude accepted (rad, rad/s or m)
MAX_OUTPUT = 1e9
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
    """A validated data file: ``model`` is :class:`~.options.Model`; ``output`` is ``angle``,
    ``omega`` or ``pose``."""

    model: Model
    output: str
    input_names: tuple
    output_names: tuple
    experiments: tuple
    warnings: tuple = ()
    source: str = ""

    def __post_init__(self):
        object.__setattr__(self, "model", Model.parse(self.model))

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
    ``[geometry]`` table).  Options given explicitly override the file, which is read through
    :func:`workbench.readers.read_toml`; every value must be a number (not a boolean or a string)
    and every length lie within :data:`MIN_LENGTH` to :data:`MAX_LENGTH` metres."""
    values = {}
    if toml_file is not None:
        from workbench.readers import read_toml

        key = str(toml_file)
        doc = read_toml(toml_file, key, what="geometry file")
        if "geometry" in doc:
            if set(doc) != {"geometry"}:
                extra = sorted(set(doc) - {"geometry"})
                raise InputError(extra[0], f"in {key}: give the geometry either at the top level or in a "
                                 f"[geometry] table, not both")
            doc = doc["geometry"]
            if not isinstance(doc, dict):
                raise InputError("geometry", f"in {key}: expected a [geometry] table, got {type(doc).__name__} "
                                 f"{_short(doc)}")
        known = {"wheel_radius", "wheel_radius_right", "wheel_radius_left", "axle_length"}
        for k, v in doc.items():
            if k not in known:
                raise InputError(k, f"unknown geometry key in {toml_file}; expected one of {sorted(known)}")
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise InputError(k, f"in {key}: expected a length in metres (a number), got "
                                 f"{type(v).__name__} {_short(v)}")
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
        except (TypeError, ValueError, OverflowError):
            raise InputError(name, f"{_short(v)} is not a number") from None
        if not math.isfinite(f) or f <= 0:
            raise InputError(name, f"must be a positive length in metres, got {_short(v)}")
        if not MIN_LENGTH <= f <= MAX_LENGTH:
            raise InputError(name, f"{f:g} m is outside the supported range {MIN_LENGTH:g} to {MAX_LENGTH:g} m")
        out.append(f)
    return Geometry(*out)


def _short(value, width: int = 40) -> str:
    text = repr(value)
    return text if len(text) <= width else text[: width - 3] + "..."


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


def _extra_cells(text: str, width: int):
    """The first line (1-based) of ``text`` with a non-empty cell beyond the header's ``width``
    columns, or ``None`` (a trailing comma on every row is only an empty last cell)."""
    import csv

    seen_header = False
    for number, line in enumerate(text.splitlines(), 1):
        body = line.split("#")[0]
        if not body.strip():
            continue
        if not seen_header:
            seen_header = True
            continue
        cells = next(csv.reader([body]), [])
        if any(c.strip() for c in cells[width:]):
            return number
    return None


def read_csv_text(text: str, key: str) -> pd.DataFrame:
    """A CSV text as a frame of strings (header stripped), every problem an :class:`InputError`
    naming ``key``.  The first column is never taken as the index (pandas does that when every
    data row ends with a comma); a row with more non-empty cells than the header is an error
    naming its line."""
    import warnings

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", pd.errors.ParserWarning)
            frame = pd.read_csv(io.StringIO(text), dtype=str, keep_default_na=False, skipinitialspace=True,
                                comment="#", index_col=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, ValueError, OverflowError, MemoryError) as exc:
        raise InputError(key, f"cannot be read as CSV ({(str(exc).splitlines() or [''])[0]})") from None
    if any(issubclass(w.category, pd.errors.ParserWarning) for w in caught):
        line = _extra_cells(text, len(frame.columns))
        if line is not None:
            raise InputError(key, f"line {line} has more cells than the header ({len(frame.columns)} columns)")
    frame.columns = [str(c).strip() for c in frame.columns]
    return frame.reset_index(drop=True)


def load_data(path, model: str | None = None, output: str | None = None) -> Dataset:
    """Read and validate an identification CSV.

    Parameters
    ----------
    path : str or path-like
        The CSV file.
    model : Model, "servo", "wmr" or None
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
        For a path that is not a regular file within the size cap, missing/misnamed columns,
        non-numeric cells, a row with more cells than the header, time not strictly increasing
        within an experiment, negative or too late times, samples closer than
        :data:`MIN_SAMPLE_INTERVAL`, values beyond :data:`MAX_INPUT`/:data:`MAX_OUTPUT`, fewer
        than 10 samples, an input zero throughout, measurements that never change.
    """
    from workbench.readers import read_text

    path = Path(path)
    text = read_text(path, str(path), what="data file")
    frame = read_csv_text(text, str(path))
    cols = _unique_columns(text, frame)
    model, output, inputs, outputs = _layout(model, output, cols)
    if frame.empty:
        raise InputError(str(path), "no data rows")
    labelled = "experiment" in cols
    values, labels, keep, warnings = _complete_rows(frame, ("t",) + inputs + outputs, labelled)
    rownum = frame.index.to_numpy() + 2
    experiments = []
    for name, rows in _experiment_rows(labels, keep, str(path)):
        label = f"experiment {name!r}" if labelled else "the file"
        t = values["t"][rows]
        _check_times(t, rownum[rows], label, labelled)
        u = np.vstack([values[c][rows] for c in inputs])
        y = np.vstack([values[c][rows] for c in outputs])
        _check_magnitudes(u, y, inputs, outputs, rownum[rows], label)
        for i, c in enumerate(outputs):
            # unwrap only what a camera wrapped: values within [-pi, pi] (continuous data are left
            # alone, so a mis-detected frame cannot shift every later sample by 2 pi)
            if c in ("angle", "theta") and np.all(np.abs(y[i]) <= np.pi + 1e-9):
                y[i] = np.unwrap(y[i])
        if model is Model.SERVO and not np.any(u[0]):
            raise InputError("U", f"input is zero throughout {label}: it carries no information about a1, a2, a3")
        if model is Model.WMR and not np.any(u):
            raise InputError("U_R", f"U_R and U_L are zero throughout {label}: it carries no information")
        experiments.append(Experiment(str(name), t, u, y))
    _check_information(experiments, inputs, outputs)
    return Dataset(model, output, inputs, outputs, tuple(experiments), tuple(warnings), str(path))


def _unique_columns(text: str, frame: pd.DataFrame) -> list:
    """The frame's column names, each unique as the header writes it (before pandas renames a
    duplicate) and after stripping whitespace."""
    cols = list(frame.columns)
    cols_raw = _header(text)
    for names in (cols_raw if cols_raw is not None and len(cols_raw) == len(cols) else cols, cols):
        seen = set()
        for c in names:
            if c in seen:
                raise InputError(c, "duplicate column (after stripping whitespace); every column name must be unique")
            seen.add(c)
    return cols


def _layout(model, output, cols) -> tuple:
    """``(model, output, input columns, output columns)``: the model detected from ``cols`` when
    ``None`` (WMR if any WMR column), the servo output (``angle`` when present, else ``omega``),
    every needed column checked present."""
    if model is None:
        model = Model.WMR if any(c in cols for c in WMR_INPUTS + WMR_OUTPUTS) else Model.SERVO
    model = Model.parse(model)
    if model is Model.SERVO:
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
    return model, output, inputs, outputs


def _complete_rows(frame: pd.DataFrame, used: tuple, labelled: bool) -> tuple:
    """``(values, labels, keep, warnings)``: the ``used`` columns as numbers, the experiment label
    of each row (``"1"`` without an ``experiment`` column), the rows without a missing value, and
    the warning that counts the dropped ones."""
    values = {c: _numeric(frame, c) for c in used}
    labels = (frame["experiment"].str.strip().to_numpy() if labelled
              else np.full(len(frame), "1", dtype=object))
    nan_rows = np.zeros(len(frame), bool)
    for c in used:
        nan_rows |= np.isnan(values[c])
    if labelled:
        nan_rows |= np.array([lab == "" for lab in labels])
    warnings = []
    if nan_rows.any():
        rows = (frame.index[nan_rows] + 2).tolist()
        shown = ", ".join(map(str, rows[:5])) + (", ..." if len(rows) > 5 else "")
        warnings.append(f"dropped {int(nan_rows.sum())} row(s) with missing values (rows {shown})")
    return values, labels, ~nan_rows, warnings


def _experiment_rows(labels, keep, key: str):
    """``(label, row indices)`` of every experiment in file order (the kept rows only), at most
    :data:`~.options.MAX_EXPERIMENTS`."""
    from workbench.identification.options import MAX_EXPERIMENTS

    codes, order = pd.factorize(pd.Series(labels[keep], dtype=object), sort=False)
    if not len(order):
        raise InputError(key, "no complete data rows")
    if len(order) > MAX_EXPERIMENTS:
        raise InputError("experiment", f"{len(order)} experiment labels; at most {MAX_EXPERIMENTS} are supported "
                         f"(each brings its own nuisance parameters and fit)")
    kept = np.flatnonzero(keep)
    groups = np.split(kept[np.argsort(codes, kind="stable")], np.cumsum(np.bincount(codes))[:-1])
    return zip(order, groups)


def _check_times(t: np.ndarray, r: np.ndarray, label: str, labelled: bool) -> None:
    """An experiment's times ``t`` (file rows ``r``): enough samples, strictly increasing, within
    0 ... :data:`MAX_TIME`, at least :data:`MIN_SAMPLE_INTERVAL` apart."""
    if t.size < MIN_SAMPLES:
        raise InputError("experiment" if labelled else "t",
                         f"{label} has {t.size} sample(s); at least {MIN_SAMPLES} are needed")
    d = np.diff(t)
    if (d <= 0).any():
        k = int(np.flatnonzero(d <= 0)[0])
        hint = "" if labelled else "; label experiments with an 'experiment' column"
        raise InputError("t", f"time is not strictly increasing in {label}: t={t[k + 1]:g} in row "
                         f"{r[k + 1]} follows t={t[k]:g} in row {r[k]}{hint}")
    if t[0] < 0:
        raise InputError("t", f"negative time t={t[0]:g} in row {r[0]} ({label}): times are seconds from the "
                         f"experiment's start, t >= 0")
    if t[-1] > MAX_TIME:
        raise InputError("t", f"t={t[-1]:g} s in row {r[-1]} ({label}) is beyond the longest supported "
                         f"experiment, {MAX_TIME:g} s")
    if d.min() < MIN_SAMPLE_INTERVAL:
        k = int(np.argmin(d))
        raise InputError("t", f"samples {d[k]:.3g} s apart in rows {r[k]}-{r[k + 1]} ({label}): below the "
                         f"shortest supported sample interval, {MIN_SAMPLE_INTERVAL:g} s")


def _check_magnitudes(u, y, inputs, outputs, r, label: str) -> None:
    """Every input within :data:`MAX_INPUT` and every measurement within :data:`MAX_OUTPUT`."""
    for c, row in [*zip(inputs, u), *zip(outputs, y)]:
        cap = MAX_INPUT if c in inputs else MAX_OUTPUT
        if np.abs(row).max() > cap:
            k = int(np.argmax(np.abs(row)))
            raise InputError(c, f"{row[k]:g} in row {r[k]} ({label}) is beyond the supported magnitude {cap:g} "
                             f"({'V' if c in inputs else 'rad, rad/s or m'})")


def _check_information(experiments, inputs, outputs) -> None:
    """The file as a whole: every input acts somewhere and some measurement changes."""
    for i, c in enumerate(inputs):
        if not any(np.any(e.u[i]) for e in experiments):
            raise InputError(c, "input is zero throughout the file: its wheel's parameters cannot be identified")
    if all(np.ptp(e.y, axis=1).max() == 0 for e in experiments):
        raise InputError(outputs[0], f"{', '.join(outputs)} never change{'s' if len(outputs) == 1 else ''} in the "
                         f"file: the measurements carry no information about the parameters")

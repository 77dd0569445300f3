"""Fuzzing the readers of issue 25 (hypothesis): the WMR geometry TOML, the servo-parameter JSON
of the WMR swarm, the input-schedule CSV, and the argv of ``identify`` and ``generate-data``.

Every input is accepted (and then satisfies the documented limits) or refused with an
:class:`~workbench.errors.InputError` on one line; any other exception is a crash.  The argv
fuzz runs the CLI in-process (``workbench.cli.main.main``) and asserts an exit code in {0, 2, 3}.

The in-suite runs are short (``EXAMPLES`` of :mod:`tests.fuzz.conftest`, fewer for the argv, whose
examples run fits); ``WORKBENCH_FUZZ_LONG=1`` runs 10 000 examples per reader:

    WORKBENCH_FUZZ_LONG=1 python -m pytest tests/identification/test_fuzz_readers.py -q
"""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.fuzz.conftest import EXAMPLES, FUZZ, LONG
from workbench.errors import InputError

DATA = Path(__file__).resolve().parents[2] / "data" / "identification"
ARGV_EXAMPLES = 300 if LONG else 12

NUMBERS = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10 ** 30, 10 ** 30),
                    st.sampled_from([0, 0.033, 0.12, -1, 1e-300, 1e300, 5e-5, 100.0, 101.0]))


def _check_error(exc: InputError) -> None:
    assert str(exc) and "\n" not in str(exc)


# --- the geometry TOML ---------------------------------------------------------------------------

GEOMETRY_KEYS = ["wheel_radius", "wheel_radius_right", "wheel_radius_left", "axle_length", "geometry", "x", ""]


def _toml_value(draw):
    kind = draw(st.integers(0, 7))
    if kind <= 2:
        x = draw(NUMBERS)
        if isinstance(x, float) and math.isnan(x):
            return "nan"
        if isinstance(x, float) and math.isinf(x):
            return "inf" if x > 0 else "-inf"
        return repr(x)
    return draw(st.sampled_from(["true", "false", '"0.03"', "[0.03, 0.1]", "{a = 1}", "1979-05-27", "'x'",
                                 "[" * 70 + "]" * 70, "[[1]]", "0x10", "1_000", "+0.1", ""]))


@st.composite
def geometry_toml(draw):
    if draw(st.integers(0, 19)) == 0:
        return draw(st.binary(max_size=60))
    lines = []
    table = draw(st.booleans())
    if table:
        lines.append(draw(st.sampled_from(["[geometry]", "[geometry.x]", "[[geometry]]", "[other]"])))
    for _ in range(draw(st.integers(0, 5))):
        lines.append(f"{draw(st.sampled_from(GEOMETRY_KEYS)) or 'k'} = {_toml_value(draw)}")
    if draw(st.integers(0, 9)) == 0:
        lines.insert(0, f"geometry = {_toml_value(draw)}")
    return "\n".join(lines).encode("utf-8")


@FUZZ
@given(content=geometry_toml())
def test_geometry_toml_reader(tmp_path_factory, content):
    from workbench.identification.data import MAX_LENGTH, MIN_LENGTH, make_geometry

    path = tmp_path_factory.getbasetemp() / "geometry.toml"
    path.write_bytes(content)
    try:
        g = make_geometry(toml_file=path)
    except InputError as exc:
        _check_error(exc)
        return
    assert all(isinstance(v, float) and MIN_LENGTH <= v <= MAX_LENGTH for v in g.as_list())


# --- the servo-parameter JSON of the WMR swarm ------------------------------------------------------

SERVO_NAMES = ["a1_R", "a2_R", "a3_R", "a1_L", "a2_L", "a3_L", "a1", "b"]
JSON_LEAVES = st.one_of(NUMBERS.filter(lambda x: not (isinstance(x, float) and not math.isfinite(x))),
                        st.booleans(), st.none(), st.text(max_size=5))


@st.composite
def servo_json(draw):
    kind = draw(st.integers(0, 19))
    if kind == 0:
        return draw(st.binary(max_size=60))
    if kind == 1:
        depth = draw(st.integers(1, 3000))
        return ("[" * depth + "]" * depth).encode()
    if kind == 2:
        return draw(st.sampled_from([b"NaN", b"[Infinity]", b"1e400", b'{"model": "wmr"}', b"", b"\xef\xbb\xbf{}"]))
    params = {}
    for name in draw(st.lists(st.sampled_from(SERVO_NAMES), max_size=8)):
        value = draw(st.one_of(JSON_LEAVES, st.lists(JSON_LEAVES, max_size=2)))
        params[name] = {"value": value} if draw(st.booleans()) else value
    if draw(st.booleans()):  # mostly-valid documents, one entry perturbed
        from workbench.systems.wmr_swarm import TABLE_9

        params = {**{k: {"value": v} for k, v in TABLE_9.items()}, **params}
    doc = {"model": draw(st.sampled_from(["wmr", "wmr", "servo", None, 3])), "parameters": params}
    if draw(st.integers(0, 9)) == 0:
        doc = draw(st.sampled_from([[doc], params, "text", 5]))
    return json.dumps(doc).encode()


@FUZZ
@given(content=servo_json())
def test_servo_params_reader(tmp_path_factory, content):
    """The reader itself (``wmr_swarm.read_servo_file``, what ``wmr.servo_params`` calls): loading the
    whole scenario around it costs about 1.5 s per example; tests/hardening/test_round2_identify.py
    goes through the scenario and the CLI."""
    from workbench.identification.specs import SERVO_LIMITS
    from workbench.systems import wmr_swarm as W

    path = tmp_path_factory.getbasetemp() / "servo.json"
    path.write_bytes(content)
    try:
        a = W.read_servo_file(str(path))
    except InputError as exc:
        _check_error(exc)
        assert exc.key == "wmr.servo_params"
        return
    assert all(math.isfinite(v) for v in a.values())
    assert 0 < a["a1_R"] <= SERVO_LIMITS.a1_max and 0 < a["a1_L"] <= SERVO_LIMITS.a1_max
    assert 0 <= a["a2_R"] <= SERVO_LIMITS.a2_max and 0 <= a["a2_L"] <= SERVO_LIMITS.a2_max


# --- the schedule CSV ---------------------------------------------------------------------------------

SCHEDULE_CELLS = st.one_of(NUMBERS.map(repr), st.sampled_from(["", "nan", "inf", "1e12", "1e6", "0", "0.5", "-0.5",
                                                               "abc", " ", "#", '"']))


@st.composite
def schedule_csv(draw):
    header = draw(st.lists(st.sampled_from(["t", "U", "U_R", "U_L", "x", " t", ""]), min_size=0, max_size=4))
    rows = []
    t = 0.0
    for _ in range(draw(st.integers(0, 8))):
        cells = []
        for col in header:
            if col.strip() == "t" and draw(st.integers(0, 4)):
                cells.append(repr(t))
                t += draw(st.sampled_from([0.5, 1.0, 5.0, 1e-9, 1e6, 1e12]))
            else:
                cells.append(draw(SCHEDULE_CELLS))
        if draw(st.integers(0, 9)) == 0:
            cells.append(draw(SCHEDULE_CELLS))  # a cell more than the header
        rows.append(",".join(cells))
    return "\n".join([",".join(header)] + rows).encode()


@FUZZ
@given(content=schedule_csv(), model=st.sampled_from(["servo", "wmr"]))
def test_schedule_reader(tmp_path_factory, content, model):
    from workbench.identification.data import MAX_INPUT
    from workbench.identification.experiments import load_schedule
    from workbench.identification.synthetic import MAX_SAMPLES, plan_work

    path = tmp_path_factory.getbasetemp() / "schedule.csv"
    path.write_bytes(content)
    try:
        s = load_schedule(path, model)
        plan = plan_work([s], 25.0, 15.0)
    except InputError as exc:
        _check_error(exc)
        return
    assert s.times[0] == pytest.approx(0.0, abs=1e-12) and np.all(np.diff(s.times) > 0)
    assert np.all(np.isfinite(s.levels)) and np.abs(s.levels).max() <= MAX_INPUT
    assert plan.total_samples <= MAX_SAMPLES


# --- the argv of identify and generate-data ----------------------------------------------------------

def _run(argv) -> int:
    from workbench.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exc:  # argparse: a malformed flag value is its usage error, exit 2
            code = exc.code
    text = err.getvalue()
    assert "Traceback" not in text, text
    if code == 2 and "usage:" not in text:
        assert len(text.strip().splitlines()) == 1, text
    return code


@pytest.fixture(scope="module")
def small_files(tmp_path_factory):
    from workbench.identification import generate, make_geometry
    from workbench.io import atomic_write_csv

    d = tmp_path_factory.mktemp("fuzz_argv")
    atomic_write_csv(d / "servo.csv", generate("servo", ["IC1", "step:-0.3"], noise=0.01, seed=1, duration=7.0))
    atomic_write_csv(d / "wmr.csv", generate("wmr", ["IC6"], noise=0.005, seed=2, duration=7.0,
                                             geometry=make_geometry(wheel_radius=0.033, axle_length=0.12)))
    (d / "g.toml").write_text("wheel_radius = 0.033\naxle_length = 0.12\n")
    (d / "bad.toml").write_text("geometry = 5\n")
    return d


VALUES = st.sampled_from(["0", "1", "-1", "1e-9", "1e9", "1e300", "nan", "inf", "0.05", "2.5", "abc", ""])
PARAM_ITEMS = st.builds(lambda n, v: f"{n}={v}", st.sampled_from(["a1", "a2", "a3", "a1_R", "a9"]), VALUES)


@st.composite
def identify_argv(draw, d):
    argv = ["identify", draw(st.sampled_from([d / "servo.csv", d / "servo.csv", d / "wmr.csv", "/dev/zero",
                                              d / "g.toml", d]))]
    argv += ["--quiet", "--no-per-experiment"]
    argv += ["--method", draw(st.sampled_from(["equation-error", "equation-error", "thesis", "output-error"]))]
    pool = [
        lambda: ["--shooting", draw(st.sampled_from(["single", "multiple"]))],
        lambda: ["--interval", draw(VALUES)],
        lambda: ["--loss", draw(st.sampled_from(["huber", "huber:0", "huber:2", "ls", "l1", "huber:nan"]))],
        lambda: ["--epsilon", draw(VALUES)],
        lambda: ["--substeps", draw(st.sampled_from(["1", "0", "4", "2000", "x"]))],
        lambda: ["--fix", draw(PARAM_ITEMS)],
        lambda: ["--initial", draw(PARAM_ITEMS)],
        lambda: ["--bounds", draw(st.sampled_from(["a2=0:100", "a2=5:1", "a3=:", "a1=0:", "a1"]))],
        lambda: ["--model", draw(st.sampled_from(["servo", "wmr"]))],
        lambda: ["--output", draw(st.sampled_from(["angle", "omega"]))],
        lambda: ["--validate", draw(st.sampled_from([d / "servo.csv", d / "wmr.csv", "/dev/zero", d]))],
        lambda: ["--geometry", draw(st.sampled_from([d / "g.toml", d / "bad.toml", "/dev/zero"]))],
        lambda: ["--wheel-radius", draw(VALUES)],
        lambda: ["--axle-length", draw(VALUES)],
        lambda: ["--json"],
        lambda: ["--strict"],
    ]
    for i in draw(st.lists(st.integers(0, len(pool) - 1), max_size=4)):
        argv += pool[i]()
    return argv


@st.composite
def generate_argv(draw, d):
    model = draw(st.sampled_from(["servo", "wmr"]))
    argv = ["generate-data", model, "--out", d / "out.csv", "--force", "--quiet", "--duration",
            draw(st.sampled_from(["8", "8", "0.1", "1e9", "nan"]))]
    pool = [
        lambda: ["--experiment", *draw(st.lists(st.sampled_from(["IC1", "IC2", "IC3", "IC4", "IC6", "servo-multi",
                                                                 "step:0.3", "step:1e300", "sine:0.5", "step:0.3,0.2",
                                                                 "step:0", "bogus"]), min_size=1, max_size=3))],
        lambda: ["--noise", draw(VALUES)],
        lambda: ["--noise-theta", draw(VALUES)],
        lambda: ["--seed", draw(st.sampled_from(["0", "-1", str(2 ** 64 - 1), str(2 ** 64), "1.5"]))],
        lambda: ["--rate", draw(st.sampled_from(["25", "0.001", "1e7", "0", "10"]))],
        lambda: ["--set", draw(PARAM_ITEMS)],
        lambda: ["--motor", "left"],
        lambda: ["--output", "omega"],
        lambda: ["--wrap"],
        lambda: ["--wheel-radius", draw(st.sampled_from(["0.033", "-1", "inf"])), "--axle-length", "0.12"],
        lambda: ["--geometry", draw(st.sampled_from([d / "g.toml", d / "bad.toml"]))],
        lambda: ["--strict"],
    ]
    for i in draw(st.lists(st.integers(0, len(pool) - 1), max_size=4)):
        argv += pool[i]()
    if "--experiment" not in argv and draw(st.booleans()):
        argv += ["--experiment", "IC1" if model == "servo" else "IC6"]
    return argv


@settings(FUZZ, max_examples=ARGV_EXAMPLES)
@given(data=st.data())
def test_identify_argv(small_files, data):
    assert _run(data.draw(identify_argv(small_files))) in (0, 2, 3)


@settings(FUZZ, max_examples=ARGV_EXAMPLES)
@given(data=st.data())
def test_generate_data_argv(small_files, data):
    assert _run(data.draw(generate_argv(small_files))) in (0, 2, 3)


class _Started(Exception):
    """Raised in place of the fit or the generation: the argv passed every check before it."""


#: the validation-layer argv fuzz (the fit and the generation replaced by _Started): an example
#: costs the parsing, the reading and the checks only, so the long run is 10 000 examples
VALIDATION_EXAMPLES = 10_000 if LONG else 30


def _run_to_start(argv) -> str:
    """'started' (the fit or the generation was reached, and replaced by _Started), or 'refused'
    (exit 2 with one line, or argparse's usage)."""
    import workbench.identification as identification

    def started(*_a, **_k):
        raise _Started

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(identification, "identify", started)
        mp.setattr(identification, "generate", started)
        try:
            code = _run(argv)
        except _Started:
            return "started"
    assert code == 2, (argv, code)  # nothing ran: only a refusal ends an example before the work
    return "refused"


@settings(FUZZ, max_examples=VALIDATION_EXAMPLES)
@given(data=st.data())
def test_identify_argv_validation(small_files, data):
    _run_to_start(data.draw(identify_argv(small_files)))


@settings(FUZZ, max_examples=VALIDATION_EXAMPLES)
@given(data=st.data())
def test_generate_data_argv_validation(small_files, data):
    _run_to_start(data.draw(generate_argv(small_files)))

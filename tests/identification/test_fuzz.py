"""Fuzzing the identification CSV loader (issue 11): every file is a Dataset or an InputError.

A short run (60 examples) is part of the default suite; ``WORKBENCH_FUZZ_LONG=1`` runs 10 000.
"""

from __future__ import annotations

import os

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from workbench.errors import InputError
from workbench.identification import load_data

LONG = os.environ.get("WORKBENCH_FUZZ_LONG") == "1"
EXAMPLES = 10_000 if LONG else 60

NAMES = ["t", "U", "angle", "omega", "experiment", "x", "y", "theta", "U_R", "U_L", "time", "", "T", "a b"]
CELLS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10 ** 30, 10 ** 30).map(str),
    st.sampled_from(["", "nan", "NA", "null", "inf", "-inf", "1e400", "0x10", "1,5", '"', "#", " ", "é", "\t"]),
    st.text(max_size=6),
)


@st.composite
def csv_bytes(draw):
    header = draw(st.lists(st.sampled_from(NAMES).map(lambda n: draw(st.sampled_from(["", " "])) + n),
                           min_size=0, max_size=8))
    n_rows = draw(st.integers(0, 14))
    monotone = draw(st.booleans())
    lines = [",".join(header)]
    for k in range(n_rows):
        cells = []
        for name in header:
            if monotone and name.strip() == "t" and draw(st.integers(0, 9)) < 8:
                cells.append(str(k * 0.04))
            elif name.strip() == "experiment" and draw(st.booleans()):
                cells.append(draw(st.sampled_from(["A", "B", " A", ""])))
            else:
                cells.append(draw(CELLS).replace("\n", " ").replace("\r", " "))
        if draw(st.integers(0, 19)) == 0:
            cells = cells[: draw(st.integers(0, len(cells)))]  # ragged row
        lines.append(",".join(cells))
    text = "\n".join(lines).encode("utf-8", "surrogatepass")
    if draw(st.integers(0, 9)) == 0:  # not UTF-8
        text = draw(st.binary(max_size=20)) + b"\xff\xfe\xc3" + text
    return text


def check(path):
    try:
        data = load_data(path)
    except InputError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    assert data.experiments and all(np.all(np.diff(e.t) > 0) for e in data.experiments)


@settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck))
@given(content=csv_bytes())
def test_csv_loader_never_crashes(tmp_path_factory, content):
    path = tmp_path_factory.getbasetemp() / "fuzz.csv"
    path.write_bytes(content)
    check(path)


def test_known_crashes_are_input_errors(tmp_path):
    """The three crashes of issue 11: non-UTF-8, a directory, a duplicate column after stripping."""
    bad = tmp_path / "latin1.csv"
    bad.write_bytes("t,U,angle\n0,0,\xe9\n".encode("latin-1"))
    dup = tmp_path / "dup.csv"
    dup.write_text("t,U, U,angle\n" + "".join(f"{k},1,1,{k}\n" for k in range(12)))
    for path, needle in ((bad, "not UTF-8"), (tmp_path, "is a folder"), (dup, "duplicate column")):
        try:
            load_data(path)
        except InputError as exc:
            assert needle in str(exc), str(exc)
        else:
            raise AssertionError(f"{path} was accepted")


def test_many_experiment_labels_are_refused_up_front(tmp_path):
    """Issue 11: 20k labels used 23.6 GB; now an InputError naming the column, before any fit."""
    lines = ["t,U,angle,experiment"] + [f"0,1,0,e{i}" for i in range(20_000)]
    path = tmp_path / "many.csv"
    path.write_text("\n".join(lines))
    try:
        load_data(path)
    except InputError as exc:
        assert exc.key == "experiment" and "20000" in str(exc)
    else:
        raise AssertionError("accepted")

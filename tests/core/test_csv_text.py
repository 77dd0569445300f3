"""csv_text is pandas's ``to_csv(index=False, float_format="%.10g", lineterminator="\\n")`` to the
byte, on frames its fast path formats (float and integer columns, at least 1000 rows) and on
those it hands to pandas (NaN, text, booleans, few rows): fuzzed with hypothesis."""

from __future__ import annotations

import numpy as np
import pandas as pd
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from workbench.csv_text import FLOAT_FORMAT, csv_text

FLOATS = st.floats(allow_nan=False, width=64) | st.sampled_from([0.0, -0.0, 1e-320, 5e-324, 1e300, -np.inf, np.inf])
INTS = st.integers(min_value=-(2**63), max_value=2**63 - 1)
NAMES = st.text(alphabet=st.characters(codec="utf-8", exclude_categories=["Cs"]), min_size=1, max_size=6)


def _pandas(frame):
    return frame.to_csv(index=False, float_format=FLOAT_FORMAT, lineterminator="\n")


@st.composite
def frames(draw):
    """A frame of 1000 to 2500 rows: its columns float64, float32, int64 or uint8, each a short
    drawn column tiled (hypothesis draws the values; the length reaches the fast path)."""
    n_cols = draw(st.integers(1, 5))
    rows = draw(st.integers(1000, 2500))
    names = draw(st.lists(NAMES, min_size=n_cols, max_size=n_cols, unique=True))
    data = {}
    for name in names:
        kind = draw(st.sampled_from(["f8", "f4", "i8", "u1"]))
        if kind == "f8":
            base = np.array(draw(st.lists(FLOATS, min_size=1, max_size=7)), float)
        elif kind == "f4":
            base = np.array(draw(st.lists(st.floats(allow_nan=False, width=32), min_size=1, max_size=7)), np.float32)
        elif kind == "i8":
            base = np.array(draw(st.lists(INTS, min_size=1, max_size=7)), np.int64)
        else:
            base = np.array(draw(st.lists(st.integers(0, 255), min_size=1, max_size=7)), np.uint8)
        data[name] = np.resize(base, rows)
    return pd.DataFrame(data)


@settings(max_examples=60, deadline=None, derandomize=True, database=None, suppress_health_check=[HealthCheck.too_slow],
          phases=[Phase.explicit, Phase.generate])  # no shrinking: a frame of 1000 rows shrinks for minutes
@given(frames())
def test_fast_path_is_pandas_to_the_byte(frame):
    assert csv_text(frame) == _pandas(frame)


@settings(max_examples=30, deadline=None, derandomize=True, database=None, suppress_health_check=[HealthCheck.too_slow],
          phases=[Phase.explicit, Phase.generate])  # no shrinking: a frame of 1000 rows shrinks for minutes
@given(frames(), st.sampled_from(["nan", "text", "bool", "short"]))
def test_other_frames_are_pandas_s(frame, change):
    frame = frame.copy()
    first = frame.columns[0]
    if change == "nan":
        frame[first] = frame[first].astype(float)
        frame.loc[3, first] = np.nan
    elif change == "text":
        frame["label"] = "a,b"
    elif change == "bool":
        frame["flag"] = np.arange(len(frame)) % 2 == 0
    else:
        frame = frame.iloc[:999]
    assert csv_text(frame) == _pandas(frame)

"""The text of a result CSV: pandas's ``to_csv`` with 10 significant digits, fast for large frames."""

from __future__ import annotations

#: how every result CSV writes a float: 10 significant digits
FLOAT_FORMAT = "%.10g"
#: rows formatted at once by :func:`csv_text`'s fast path
_CSV_BLOCK = 20_000


def csv_text(frame) -> str:
    """``frame.to_csv(index=False, float_format=FLOAT_FORMAT, lineterminator="\\n")``, the same
    text: pandas formats each value through a Python call (about 3 µs a value; a large swarm's
    agents.csv held 16 million), so a frame of float columns without NaN and of integer columns
    is formatted here a block of rows at a time by one ``%`` of a row format repeated (C's
    printf formatting, the same ``%.10g`` and ``%d``); anything else (NaN, text, booleans,
    dates) is pandas's.  ``tests/core/test_csv_text.py`` fuzzes the two against each other."""
    import numpy as np

    pandas = lambda f: f.to_csv(index=False, float_format=FLOAT_FORMAT, lineterminator="\n")  # noqa: E731
    simple = frame.columns.is_unique and frame.columns.nlevels == 1
    kinds = [frame[c].dtype.kind for c in frame.columns] if simple else ["O"]
    if len(frame) < 1000 or not kinds or any(k not in "fiu" for k in kinds):
        return pandas(frame)
    floats = [c for c, k in zip(frame.columns, kinds) if k == "f"]
    if floats and np.isnan(frame[floats].to_numpy(float)).any():
        return pandas(frame)
    row = ",".join(FLOAT_FORMAT if k == "f" else "%d" for k in kinds) + "\n"
    columns = [frame[c].to_numpy() for c in frame.columns]
    parts = [pandas(frame.iloc[:0])]  # the header, quoted as pandas quotes it
    for start in range(0, len(frame), _CSV_BLOCK):
        block = [col[start : start + _CSV_BLOCK].tolist() for col in columns]
        values = [v for r in zip(*block) for v in r]
        parts.append((row * len(block[0])) % tuple(values))
    return "".join(parts)

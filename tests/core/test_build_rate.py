"""The build notice's estimate is measured on the machine that builds (codegen/compile.py).

The fixed seconds-a-byte constants were calibrated on one machine and were 5-10x off on another;
each build now records its own rate beside the libraries, and the next notice uses it.
"""

import json

import pytest

from workbench.codegen import compile as C


def _build(tmp_path, code, name, seen, extra=()):
    try:
        with C.build_notices(seen.append):
            C.build_library(code, name, extra, folder=tmp_path)
    except C.CompilerUnavailable as exc:  # pragma: no cover - a broken toolchain
        pytest.skip(str(exc))


def test_the_next_estimate_uses_the_rate_this_machine_measured(tmp_path):
    if C.compiler() is None:
        pytest.skip("no C compiler")
    seen = []
    first = "double wb_rate_a(double x) { return 2.0 * x; }\n"
    _build(tmp_path, first, "rate_a", seen)
    assert seen[0].seconds_per_byte is None  # nothing measured yet: the documented constant
    assert seen[0].estimate_s == pytest.approx(seen[0].code_bytes * C.COMPILE_SECONDS_PER_BYTE)
    rate = C.measured_rate(tmp_path, fast_build=False)
    assert rate is not None and rate > 0
    assert C.measured_rate(tmp_path, fast_build=True) is None  # -O1 is measured on its own
    second = "double wb_rate_b(double x) { return 3.0 * x; }\n"
    _build(tmp_path, second, "rate_b", seen)
    assert seen[1].seconds_per_byte == rate
    assert seen[1].estimate_s == pytest.approx(seen[1].code_bytes * rate)
    assert set(json.loads((tmp_path / C.RATE_FILE).read_text())) == {"O3"}


@pytest.mark.parametrize("text", ["", "not json", "[1, 2]", '{"O3": "fast"}', '{"O3": -1}', '{"O3": NaN}'])
def test_a_damaged_rate_file_is_ignored_and_a_build_rewrites_it(tmp_path, text):
    if C.compiler() is None:
        pytest.skip("no C compiler")
    (tmp_path / C.RATE_FILE).write_text(text)
    assert C.measured_rate(tmp_path, fast_build=False) is None
    seen = []
    _build(tmp_path, f"double wb_rate_c(double x) {{ return x + {len(text)}.0; }}\n", "rate_c", seen)
    assert seen[0].seconds_per_byte is None
    assert C.measured_rate(tmp_path, fast_build=False) > 0

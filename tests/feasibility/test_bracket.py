"""The bisection bracket logic of the u_sat_min search (pure functions)."""

import math

import pytest

from workbench.feasibility.bracket import Bracket, bisect, next_probe, update


def threshold_probe(threshold, witness_of=None, log=None):
    def probe(U):
        if log is not None:
            log.append(U)
        ok = U >= threshold
        return ok, (witness_of(U) if (ok and witness_of) else (U if ok else None))
    return probe


@pytest.mark.parametrize("thr", [3.0, 12.34, 99.99, 0.05])
def test_finds_threshold_within_tolerance(thr):
    out = bisect(threshold_probe(thr), floor=0.0, upper=100.0, tol=0.1)
    assert thr <= out.value <= thr + 0.1
    assert out.bracket.hi - out.bracket.lo <= 0.1
    # one probe of the upper end, then ceil(log2(100 / 0.1)) halvings
    assert out.n_probes == 1 + math.ceil(math.log2(100 / 0.1))


def test_out_of_reach_when_upper_fails():
    log = []
    out = bisect(threshold_probe(250.0, log=log), floor=10.0, upper=200.0, tol=0.1)
    assert out.out_of_reach and out.value is None and out.bracket is None
    assert log == [200.0] and out.n_probes == 1


def test_known_feasible_upper_is_not_probed_and_floor_is_not_probed():
    log = []
    out = bisect(threshold_probe(12.0, log=log), floor=11.0, upper=200.0, tol=0.1, upper_witness=14.0)
    assert 200.0 not in log and 11.0 not in log and 14.0 not in log
    assert 12.0 <= out.value <= 12.1
    assert out.n_probes == len(log) == math.ceil(math.log2(3.0 / 0.1))


def test_witness_shrinks_the_upper_end():
    # a feasible run at U only ever used 0.5·U + 6 (< U for U > 12): that bound is feasible too
    out = bisect(threshold_probe(12.0, witness_of=lambda U: max(12.0, 0.5 * U + 6)), 0.0, 200.0, 0.1)
    assert 12.0 <= out.value <= 12.1
    assert out.n_probes < 1 + math.ceil(math.log2(200 / 0.1))


def test_floor_above_upper_end_returns_upper():
    out = bisect(threshold_probe(5.0), floor=50.0, upper=20.0, tol=0.1)
    assert out.value == 20.0 and out.n_probes == 1


def test_update_and_next_probe():
    b = Bracket(10.0, 20.0)
    assert next_probe(b, 0.1) == 15.0
    assert update(b, 15.0, True) == Bracket(10.0, 15.0)
    assert update(b, 15.0, True, witness=13.0) == Bracket(10.0, 13.0)
    assert update(b, 15.0, False) == Bracket(15.0, 20.0)
    assert next_probe(Bracket(10.0, 10.05), 0.1) is None
    with pytest.raises(ValueError):
        bisect(threshold_probe(1.0), 0.0, 2.0, tol=0.0)

"""Fuzz: ``workbench simulate`` argv (generated combinations of its options, issue 25).

Each example runs ``workbench.cli.main.main`` in-process on a generated option list, always with
``--set t_final=0.002 --set output_every=1 --no-plots --quiet`` and a fresh ``--out``, in a fresh
empty working folder.  It must exit 0, 1, 2 or 3 (argparse usage errors are a SystemExit with
code 2) with no other exception escaping, and on exit 2 write nothing (no ``--out`` folder, no
``runs/``).  Every accepted example runs a closed loop (a build and two steps, about a second),
so the in-suite count is small (:data:`EXAMPLES`); ``WORKBENCH_FUZZ_LONG=1`` runs
:data:`LONG_EXAMPLES`.  ``--jit`` (a C build of minutes) and ``--animate`` (a GIF) are left out
of the generated options; their refusals are covered in tests/hardening/test_round2_scenarios.py.
"""

import json
import os

from hypothesis import given, settings
from hypothesis import strategies as st

from tests.fuzz.conftest import FUZZ, LONG
from workbench.cli.main import main

EXAMPLES = 12
LONG_EXAMPLES = 1000

SCENARIOS = st.sampled_from(["thesis-3.4", "aggregation", "formation", "foraging-plane", "thesis-5.2", "thesis-5.4",
                             "no-such-scenario"])
NUMBERS = st.sampled_from(["5", "30", "-5", "0", "inf", "-inf", "nan", "1e400", "1e7", "1e-9", "0.001", "abc", "",
                           "1" * 300])
SETS = st.sampled_from([
    "u_max=10", "u_max=30", "allocation=pinv", "allocation=saturated", "T_des=max(log(t-30), 1)", "T_des=sqrt(t)+1",
    "J_des=cos(t)", "T_des=" + "1" * 300, "dimension=2.5", "interaction.family=[nan, nan]", "wmr.plant=actuated",
    "simulation.compile=none", "simulation.compile=auto", "camera.rate=10", "lowlevel.controller=io", "agents.count=20000", "T_des=6",
    "allocation.u_max_transient=40", "allocation.t_transient=0.001",
])


def _options(servo_file):
    one = st.one_of(
        st.tuples(st.just("--allocation"), st.sampled_from(["pinv", "saturated", "magic"])),
        st.tuples(st.just("--u-max"), NUMBERS),
        st.tuples(st.just("--u-max-transient"), NUMBERS),
        st.tuples(st.just("--t-transient"), NUMBERS),
        st.tuples(st.just("--plant"), st.sampled_from(["kinematic", "actuated", "hover"])),
        st.tuples(st.just("--low-level"), st.sampled_from(["dfl", "io", "pid"])),
        st.tuples(st.just("--servo-params"), st.sampled_from([servo_file, "/nonexistent.json", "/dev/null", "/"])),
        st.tuples(st.just("--camera"), st.sampled_from(["25,0.005", "0,0", "-1,1", "x", "25", "inf,1", "1e400,0"])),
        st.tuples(st.just("--set"), SETS),
        st.tuples(st.just("--strict")),
        st.tuples(st.just("--force")),
        st.tuples(st.just("--no-jit")),  # (--jit is left out: a cold build, see above)
    )
    return st.lists(one, max_size=4).map(lambda opts: [a for o in opts for a in o])


def _servo_file(folder):
    from workbench.systems.wmr_swarm import TABLE_9

    path = folder / "servo.json"
    path.write_text(json.dumps({"model": "wmr", "parameters": {k: {"value": v} for k, v in TABLE_9.items()}}))
    return str(path)


def _simulate(tmp_path_factory, scenario, options):
    """``simulate SCENARIO OPTIONS`` (two steps, no figures, quiet, a fresh --out) in a fresh
    empty working folder: (argv, exit code, the --out path, the working folder)."""
    work = tmp_path_factory.mktemp("cwd")
    out = work.parent / f"{work.name}-out"
    argv = ["simulate", scenario, *options, "--set", "t_final=0.002", "--set", "output_every=1", "--no-plots",
            "--quiet", "--out", str(out)]
    here = os.getcwd()
    os.chdir(work)
    try:
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse: a usage error
            code = exc.code
    finally:
        os.chdir(here)
    return argv, code, out, work


def test_simulate_argv(tmp_path_factory):
    servo = _servo_file(tmp_path_factory.mktemp("servo"))
    runs = {"count": 0}

    @settings(FUZZ, max_examples=LONG_EXAMPLES if LONG else EXAMPLES)
    @given(SCENARIOS, _options(servo))
    def check(scenario, options):
        argv, code, out, work = _simulate(tmp_path_factory, scenario, options)
        assert code in (0, 1, 2, 3), (argv, code)
        if code == 2:
            assert not out.exists(), f"exit 2 but {out} was written: {argv}"
            assert not any(work.iterdir()), f"exit 2 but the working folder holds {list(work.iterdir())}: {argv}"
        runs["count"] += 1

    check()
    assert runs["count"] >= 1


class _Started(Exception):
    """Raised in place of building the closed loop: the argv passed every check before it."""


#: the validation-layer fuzz: every example stops where the run would be built, so an example
#: costs the parsing and the scenario's checks only (about 0.1-0.3 s): 10 000 in the long run
VALIDATION_EXAMPLES = 40
LONG_VALIDATION_EXAMPLES = 10_000


def test_simulate_argv_validation(tmp_path_factory, monkeypatch):
    """The same generated argv, with the closed loop (Chapter 3) and every other kind's
    ``simulate`` replaced by :class:`_Started`: each example exits 2 with one line and writes
    nothing, or reaches the build; never another exception.  The checks made while building (the
    neighbour lists' capacity, say) and the runs themselves are fuzzed by :func:`test_simulate_argv`."""
    import workbench.systems.closed_loop as closed_loop
    from workbench.systems import KINDS, kind_module

    def started(*_a, **_k):
        raise _Started

    monkeypatch.setattr(closed_loop, "ClosedLoop", started)  # the energetic swarm (Ch. 3)
    for kind in KINDS:  # Chapter 2's kinds and the WMR swarm
        monkeypatch.setattr(kind_module(kind), "simulate", started)
    servo = _servo_file(tmp_path_factory.mktemp("servo"))
    seen = {"started": 0, "refused": 0}

    @settings(FUZZ, max_examples=LONG_VALIDATION_EXAMPLES if LONG else VALIDATION_EXAMPLES)
    @given(SCENARIOS, _options(servo))
    def check(scenario, options):
        try:
            argv, code, out, work = _simulate(tmp_path_factory, scenario, options)
        except _Started:
            seen["started"] += 1
            return
        assert code == 2, (argv, code)  # nothing ran: only a refusal can end an example before the build
        seen["refused"] += 1
        assert not out.exists(), f"exit 2 but {out} was written: {argv}"
        assert not any(work.iterdir()), f"exit 2 but the working folder holds {list(work.iterdir())}: {argv}"

    check()
    assert seen["started"] >= 1 and seen["refused"] >= 1, seen

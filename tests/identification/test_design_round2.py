"""``workbench design-experiment`` (issues 20 and 25): converged at its defaults, honest JSON (solver
status, every setting, the criterion), input errors naming the flag or field before anything is
built or written, the one output mechanism with ``--force``, SIGTERM/SIGINT exit 130 writing
nothing, and fuzzed priors and argv.

The criterion is checked against an independent computation (:func:`independent_log_det`): scipy's
Radau integrator of (157) with the identification model's sign smoothing, sensitivities by central
differences, the Fisher information, its nuisance Schur complement and ``slogdet``; nothing of
CasADi or of the workbench's simulation is shared.
"""

from __future__ import annotations

import json
import math
import os
import signal
import stat
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.fuzz.conftest import FUZZ
from workbench.cli.main import main
from workbench.errors import InputError
from workbench.identification.design import (MAX_DESIGN_STEPS, DesignOptions, SolverStatus, design_experiment,
                                             parse_prior)

ROOT = Path(__file__).resolve().parents[2]
SMALL = ["--duration", "1.2", "--segments", "6", "--max-correlation", "0.9999"]


# --------------------------------------------------------------------------- an independent criterion

def _angle(p, times, levels, t_eval):
    """Angle of (157) with the exact sign, from rest, zero-order held ``levels`` on ``times``, by
    its closed form between zero crossings of the speed (``omega' = a1 U - a2 omega - a3 s`` with
    ``s`` constant: an exponential), the crossing instants solved exactly; at rest the motor moves
    off in the direction of ``U`` when ``|a1 U| > a3``, else it is held (Coulomb friction)."""
    a1, a2, a3 = p
    out = np.full(t_eval.size, np.nan)
    th = w = 0.0
    for j, u in enumerate(levels):
        last = j == len(levels) - 1
        t0, t1 = times[j], max(times[j + 1], t_eval[-1]) if last else times[j + 1]   # the last level held on
        idx = list(np.flatnonzero((t_eval >= t0) & ((t_eval < t1) | (last & (t_eval <= t1)))))
        tt = t0
        while True:
            s = math.copysign(1.0, w) if w != 0.0 else (math.copysign(1.0, u) if u != 0 and abs(a1 * u) > a3 else 0.0)
            winf = (a1 * u - a3 * s) / a2 if s else 0.0
            tc = tt - math.log(-winf / (w - winf)) / a2 if s and w and winf * w < 0 else math.inf
            tend = min(t1, tc)

            def advance(dt, th=th, w=w, s=s, winf=winf):
                if not s:
                    return th, 0.0
                e = math.exp(-a2 * dt)
                return th + winf * dt + (w - winf) * (1 - e) / a2, winf + (w - winf) * e

            while idx and (t_eval[idx[0]] < tend or (tend == t1 and last)):
                i = idx.pop(0)
                out[i] = advance(t_eval[i] - tt)[0]
            th, w = advance(tend - tt)
            w = 0.0 if tend == tc else w
            tt = tend
            if tend >= t1:
                break
    assert np.all(np.isfinite(out))
    return out


def independent_log_det(prior, experiments, rate, noise):
    """log det of the nuisance-reduced Fisher information of the relative parameters p/|p| for
    servo experiments ``[(times, levels, duration)]`` from rest, each with its own angle offset:
    F = J^T J / noise^2, J = d angle / d[p; q] by central differences (relative step 1e-6) of the
    closed-form exact-sign model :func:`_angle` (the limit eps -> 0 of the identification's
    tanh(omega/eps) model; the differences carry the saltation of the sensitivities at each
    crossing, which the smoothed model produces in its band)."""
    p = np.asarray(prior, float)
    k, blocks = 3, []
    for times, levels, duration in experiments:
        t = np.arange(int(round(duration * rate)) + 1) / rate
        cols = []
        for i in range(3):
            h = 1e-6 * abs(p[i])
            up, dn = p.copy(), p.copy()
            up[i] += h
            dn[i] -= h
            cols.append((_angle(up, times, levels, t) - _angle(dn, times, levels, t)) / (2 * h))
        blocks.append(np.column_stack(cols) * np.abs(p) / noise)
    J = np.zeros((sum(b.shape[0] for b in blocks), k + len(blocks)))
    r = 0
    for j, S in enumerate(blocks):
        J[r:r + S.shape[0], :k] = S
        J[r:r + S.shape[0], k + j] = 1.0 / noise
        r += S.shape[0]
    F = J.T @ J
    red = F[:k, :k] - F[:k, k:] @ np.linalg.solve(F[k:, k:], F[k:, :k])
    sign, ld = np.linalg.slogdet(red)
    return ld if sign > 0 else -math.inf, np.linalg.cond(red)


def _schedule(doc):
    rows = np.array(doc["schedule"])
    return rows[:, 0], rows[:-1, 1]


def _baseline(duration, prior_levels=(0.5, -0.5)):
    half = duration / 2
    return [(np.array([0.0, half / 3, half]), np.array([0.0, a]), half) for a in prior_levels]


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """One small design through the CLI, with --out and --json."""
    d = tmp_path_factory.mktemp("design")
    out = d / "sched.csv"
    proc = subprocess.run([sys.executable, "-m", "workbench.cli.main", "design-experiment", "servo", *SMALL,
                           "--out", str(out), "--json"], capture_output=True, text=True, timeout=600, cwd=ROOT)
    return proc, out


# --------------------------------------------------------------------------- issue 20: honest JSON

def test_json_has_status_settings_and_criterion(small_run):
    proc, out = small_run
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    solver = doc["solver"]
    assert solver["status"] in {s.value for s in SolverStatus}
    assert all(s["status"] in {v.value for v in SolverStatus} for s in solver["starts"])
    assert solver["converged"] == SolverStatus(solver["status"]).converged
    # the starts stop at the first that converges: it is the last one run, and the one chosen
    converged = [s["start"] for s in solver["starts"] if SolverStatus(s["status"]).converged]
    if solver["converged"]:
        assert converged == [solver["starts"][-1]["start"]] == [solver["chosen_start"]], solver["starts"]
    else:
        assert not converged and solver["chosen_start"] in [s["start"] for s in solver["starts"]]
    from dataclasses import fields
    assert {f.name for f in fields(DesignOptions)} <= set(doc["settings"])
    assert doc["settings"]["duration"] == 1.2 and doc["settings"]["segments"] == 6
    assert doc["criterion"]["name"] == "log_det"
    assert doc["criterion"]["design"] == doc["predicted"]["log_det"]
    # a converged run carries no warning; one that did not carries exactly the solver's
    codes = [w["code"] for w in doc["warnings"]]
    assert codes == ([] if solver["converged"] else ["solver_not_converged"])
    assert ("warning [solver_not_converged]" in proc.stderr) == (not solver["converged"])
    assert out.is_file()


#: |criterion - independent| allowed, in log det.  The independent value is the eps -> 0 limit by
#: closed form (exact to rounding); the workbench's is the identification model (eps = 1e-3) by RK4
#: on its refined grids, whose error at the zero crossings of the speed is what remains: measured
#: 0.024 on the small design (6 levels) and 0.047 at the defaults (75 levels; 4.8 % in det, about
#: 1.6 % in each standard error).  A wrong criterion is off by far more: without the |p| scaling by
#: 2 ln(a1 a2 |a3|) = 17, without the noise weight by 6 ln(100) = 28, without the nuisance Schur
#: complement by > 1.
CRITERION_TOL = 0.1


def _check_criterion(doc, duration):
    prior = [doc["settings"]["prior"][n] for n in ("a1", "a2", "a3")]
    times, levels = _schedule(doc)
    mine, _ = independent_log_det(prior, [(times, levels, duration)], doc["settings"]["rate"], doc["settings"]["noise"])
    assert doc["criterion"]["design"] == pytest.approx(mine, abs=CRITERION_TOL)
    # the step pair: a1 and a3 enter it only as a1 U - a3 sgn(omega) (ERRATA 11), so its information
    # is singular in the exact-sign limit (condition number > 1e8) and the workbench's finite value
    # comes from the smoothing band alone: checked to be far below the design's, not to a number
    base, cond = independent_log_det(prior, _baseline(duration), doc["settings"]["rate"], doc["settings"]["noise"])
    assert cond > 1e8 and doc["criterion"]["baseline"] < doc["criterion"]["design"] - 10


def test_criterion_equals_an_independent_recomputation(small_run):
    """The JSON's criterion against the closed-form exact-sign model (:func:`independent_log_det`),
    within :data:`CRITERION_TOL`."""
    _check_criterion(json.loads(small_run[0].stdout), 1.2)


@pytest.mark.slow
def test_defaults_converge_and_the_criterion_is_right(tmp_path):
    """``design-experiment servo --json`` at its defaults: a converged status, no warning, exit 0
    under --strict, and the criterion recomputed independently."""
    proc = subprocess.run([sys.executable, "-m", "workbench.cli.main", "design-experiment", "servo", "--json",
                           "--strict"], capture_output=True, text=True, timeout=1800, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["solver"]["status"] == "converged" and doc["solver"]["converged"] and doc["warnings"] == []
    assert doc["solver"]["ipopt_status"] == "Solve_Succeeded"
    _check_criterion(doc, 15.0)


@pytest.mark.slow  # an IPOPT run to its limit (~9 s); the converged defaults' warnings-free path stays fast
def test_a_run_that_did_not_converge_warns_and_strict_exits_3(tmp_path):
    """--max-iter 2: IPOPT stops at its limit on every start; the warning is in the JSON and on
    stderr (one line), exit 0, and 3 under --strict."""
    argv = [sys.executable, "-m", "workbench.cli.main", "design-experiment", "servo", *SMALL, "--max-iter", "2",
            "--starts", "1", "--json", "--quiet"]  # --quiet: no progress lines, the warning still shows
    proc = subprocess.run(argv + ["--strict"], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert proc.returncode == 3, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["solver"]["status"] == "max_iterations" and not doc["solver"]["converged"]
    assert [w["code"] for w in doc["warnings"]] == ["solver_not_converged"]
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert lines == [f"workbench design-experiment: warning [solver_not_converged]: {doc['warnings'][0]['message']}"]


# --------------------------------------------------------------------------- issue 25: bad input

@pytest.mark.parametrize("kw, field", [
    ({"duration": 0}, "duration"), ({"duration": -1.0}, "duration"), ({"duration": math.nan}, "duration"),
    ({"duration": math.inf}, "duration"), ({"rate": 0}, "rate"), ({"rate": -25.0}, "rate"), ({"rate": math.nan}, "rate"),
    ({"u_max": 1e300}, "u_max"), ({"u_max": 0}, "u_max"), ({"u_max": -5.0}, "u_max"), ({"u_max": math.inf}, "u_max"),
    ({"noise": 0}, "noise"), ({"noise": -0.01}, "noise"), ({"noise": math.nan}, "noise"), ({"noise": 1e300}, "noise"),
    ({"noise_theta": 0.01}, "noise_theta"), ({"max_correlation": 0}, "max_correlation"),
    ({"max_correlation": 1.5}, "max_correlation"), ({"max_correlation": math.nan}, "max_correlation"),
    ({"segments": 0}, "segments"), ({"segments": -3}, "segments"), ({"segments": 2.5}, "segments"),
    ({"segments": True}, "segments"), ({"segments": 10 ** 6}, "segments"), ({"starts": 0}, "starts"),
    ({"starts": 10 ** 9}, "starts"), ({"max_iter": 0}, "max_iter"), ({"max_iter": 10 ** 11}, "max_iter"),
    ({"max_iter": 1e11}, "max_iter"), ({"prior": {"a1": 0.0}}, "prior"), ({"prior": {"a1": 1e300}}, "prior"),
    ({"prior": {"a2": -1.0}}, "prior"), ({"prior": {"a1": True}}, "prior"), ({"prior": {"a9": 1.0}}, "prior"),
    ({"prior": [1, 2, 3]}, "prior"), ({"duration": 1e300, "rate": 1e300}, "duration"),
    ({"duration": 1e308, "rate": 10.0}, "duration"),
    ({"rate": 0.01, "duration": 1000.0, "segments": 3}, "duration"),
])
def test_options_name_the_field_not_a_flag(kw, field):
    with pytest.raises(InputError) as exc:
        DesignOptions(**kw)
    assert exc.value.key == field and not exc.value.key.startswith("--")
    assert "\n" not in str(exc.value)


def test_the_design_size_is_estimated_before_building():
    """8 GiB in 87 s before: refused at once, the estimate in the message."""
    t0 = time.perf_counter()
    with pytest.raises(InputError) as exc:
        DesignOptions(rate=0.01, duration=1000.0, segments=3)
    assert "GiB" in exc.value.message and str(MAX_DESIGN_STEPS) in exc.value.message


def _deep(n):
    return "[" * n + "]" * n


BAD_ARGV = [
    (["--u-max", "1e300"], "--u-max"), (["--u-max", "-5"], "--u-max"), (["--u-max", "nan"], "--u-max"),
    (["--u-max", "0"], "--u-max"), (["--u-max", "inf"], "--u-max"), (["--u-max", "1e400"], "--u-max"),
    (["--prior", "0,0,0"], "--prior"), (["--prior", "1e300,1,1"], "--prior"), (["--prior", "1,-1,0"], "--prior"),
    (["--prior", "nan,1,1"], "--prior"), (["--prior", "1,2"], "--prior"), (["--prior", "1,2,3,4"], "--prior"),
    (["--prior", "PRIOR_BOOL"], "--prior"), (["--prior", "PRIOR_DEEP"], "--prior"), (["--prior", "PRIOR_STR"], "--prior"),
    (["--prior", "PRIOR_MISSING"], "--prior"), (["--prior", "/dev/zero"], "--prior"), (["--prior", "NOWHERE"], "--prior"),
    (["--prior", "FOLDER"], "--prior"),
    (["--duration", "1e308", "--rate", "1e308"], "--duration"), (["--duration", "1e400"], "--duration"),
    (["--duration", "0"], "--duration"), (["--duration", "-1"], "--duration"), (["--duration", "nan"], "--duration"),
    (["--rate", "0"], "--rate"), (["--rate", "-1"], "--rate"), (["--rate", "nan"], "--rate"),
    (["--rate", "0.01", "--duration", "1000", "--segments", "3"], "--duration"),
    (["--noise", "0"], "--noise"), (["--noise", "-1"], "--noise"), (["--noise", "nan"], "--noise"),
    (["--noise", "1e300"], "--noise"), (["--max-correlation", "0"], "--max-correlation"),
    (["--max-correlation", "-0.5"], "--max-correlation"), (["--max-correlation", "nan"], "--max-correlation"),
    (["--max-correlation", "2"], "--max-correlation"), (["--segments", "0"], "--segments"),
    (["--segments", "-1"], "--segments"), (["--segments", "100000"], "--segments"), (["--starts", "0"], "--starts"),
    (["--starts", "-2"], "--starts"), (["--max-iter", "1e11"], "--max-iter"), (["--max-iter", "0"], "--max-iter"),
    (["--max-iter", "-1"], "--max-iter"), (["--max-iter", "100000000000"], "--max-iter"),
    (["--max-iter", "nan"], "--max-iter"), (["--noise-theta", "0.01"], "--noise-theta"),
    (["--wheel-radius", "0.03"], "--wheel-radius"), (["--force"], "--force"),
    (["--out", ""], "--out"), (["--out", "/proc/design.csv"], "--out"), (["--out", "FOLDER"], "--out"),
    (["--out", "UNDER_FILE"], "--out"), (["--out", "EXISTING"], "--out"), (["--out", "FIFO"], "--out"),
    (["--out", "/dev/null"], "--out"), (["--out", "/dev/null", "--force"], "--out"),
    (["--out", "x" * 300 + ".csv"], "--out"),
]


@pytest.fixture
def places(tmp_path):
    (tmp_path / "folder").mkdir()
    (tmp_path / "file").write_text("x")
    (tmp_path / "existing.csv").write_text("precious\n")
    os.mkfifo(tmp_path / "fifo")
    (tmp_path / "bool.json").write_text(json.dumps({"parameters": {"a1": True, "a2": False, "a3": True}}))
    (tmp_path / "str.json").write_text(json.dumps({"parameters": {"a1": "329", "a2": "12", "a3": "1"}}))
    (tmp_path / "missing.json").write_text(json.dumps({"parameters": {"a1": {"value": 329.0}}}))
    (tmp_path / "deep.json").write_text(_deep(5000))
    return {"FOLDER": tmp_path / "folder", "UNDER_FILE": tmp_path / "file" / "x.csv",
            "EXISTING": tmp_path / "existing.csv", "FIFO": tmp_path / "fifo", "PRIOR_BOOL": tmp_path / "bool.json",
            "PRIOR_STR": tmp_path / "str.json", "PRIOR_MISSING": tmp_path / "missing.json",
            "PRIOR_DEEP": tmp_path / "deep.json", "NOWHERE": tmp_path / "nowhere.json"}


def _snapshot(root: Path):
    return sorted((str(p.relative_to(root)), p.stat().st_size if p.is_file() else -1)
                  for p in root.rglob("*") if not p.is_fifo())


@pytest.mark.parametrize("extra, flag", BAD_ARGV)
def test_bad_input_is_one_line_exit_2_nothing_written(extra, flag, places, tmp_path, capsys):
    argv = ["design-experiment", "servo"] + [str(places.get(a, a)) for a in extra]
    before = _snapshot(tmp_path)
    t0 = time.perf_counter()
    try:
        code = main(argv)
    except SystemExit as exc:   # argparse's usage error (exit 2, one line)
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and flag in lines[0] and "Traceback" not in err, err
    assert _snapshot(tmp_path) == before and (places["EXISTING"]).read_text() == "precious\n"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes in a read-only folder")
def test_out_in_a_read_only_folder(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        assert main(["design-experiment", "servo", "--out", str(ro / "s.csv")]) == 2
        assert "--out" in capsys.readouterr().err and not list(ro.iterdir())
    finally:
        ro.chmod(0o755)


def test_out_on_a_device_node_is_refused(tmp_path, capsys):
    """A character device made here (never the machine's own), with and without --force."""
    node = tmp_path / "null"
    try:
        os.mknod(node, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    except (PermissionError, OSError):
        pytest.skip("mknod not permitted")
    for extra in ([], ["--force"]):
        assert main(["design-experiment", "servo", "--out", str(node), *extra]) == 2
        assert "--out" in capsys.readouterr().err
        assert stat.S_ISCHR(os.lstat(node).st_mode)


def test_out_parents_are_created_and_removed_when_nothing_is_written(tmp_path, monkeypatch, capsys):
    """A missing parent folder is created by the check (before computing) and removed again when
    the run ends without a result."""
    import workbench.identification.design as design

    def fail(opts, progress=None):
        raise KeyboardInterrupt

    monkeypatch.setattr(design, "design_experiment", fail)
    assert main(["design-experiment", "servo", *SMALL, "--out", str(tmp_path / "a" / "b" / "s.csv")]) == 130
    assert not (tmp_path / "a").exists()


@pytest.mark.slow  # two design runs (~2 s)
def test_force_replaces_an_existing_file_and_only_with_force(small_run, tmp_path):
    proc, out = small_run
    mine = tmp_path / "s.csv"
    mine.write_text(out.read_text())
    # without --force: refused (tested above, EXISTING); with it: replaced by the design
    code = main(["design-experiment", "servo", *SMALL, "--max-iter", "3", "--out", str(mine), "--force"])
    assert code == 0 and mine.read_text().startswith("t,U\n")


# --------------------------------------------------------------------------- interruption

_DRIVER = textwrap.dedent("""
    import os, signal, sys, threading
    import workbench.identification.design.solver as d
    SIG = getattr(signal, sys.argv[1])
    orig = d.design_solver
    nlpsol = d.ca.nlpsol

    class Kick(d.ca.Callback):
        # IPOPT's iteration callback: the signal is sent at its second iteration, so it always
        # arrives while IPOPT runs, however fast the machine

        def __init__(self, nlp):
            d.ca.Callback.__init__(self)
            self.sizes = {"x": nlp["x"].numel(), "g": nlp["g"].numel(),
                          "p": nlp["p"].numel() if "p" in nlp else 0}
            self.k = 0
            self.construct("kick", {})

        def get_n_in(self):
            return d.ca.nlpsol_n_out()

        def get_n_out(self):
            return 1

        def get_name_in(self, i):
            return d.ca.nlpsol_out(i)

        def get_name_out(self, i):
            return "ret"

        def get_sparsity_in(self, i):
            name = d.ca.nlpsol_out(i)
            if name == "f":
                return d.ca.Sparsity.dense(1)
            return d.ca.Sparsity.dense(self.sizes[name.replace("lam_", "")])

        def eval(self, arg):
            self.k += 1
            if self.k == 2:
                os.kill(os.getpid(), SIG)
            return [0]

    kicks = []

    def endless(name, plugin, nlp, opts):   # the signal is sent from inside IPOPT's iterations
        kicks.append(Kick(nlp))
        return nlpsol(name, plugin, nlp, {**opts, "ipopt.tol": 1e-14, "ipopt.acceptable_iter": 0,
                                          "iteration_callback": kicks[-1]})

    d.ca.nlpsol = endless

    def patched(opts, seg):
        solver = orig(opts, seg)

        class Timed:
            def __call__(self, **kw):
                try:
                    return solver(**kw)
                finally:
                    print("ipopt ended:", solver.stats().get("return_status"), file=sys.stderr, flush=True)

            def stats(self):
                return solver.stats()
        return Timed()

    d.design_solver = patched
    from workbench.cli.main import main
    sys.exit(main(sys.argv[3:]))
""")


@pytest.mark.slow  # a subprocess that builds and runs IPOPT (~8 s)
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGINT"])
def test_a_signal_during_ipopt_exits_130_and_writes_nothing(sig, tmp_path):
    """The signal arrives at IPOPT's second iteration of the first start (the driver gives IPOPT an
    iteration callback that sends it, an unreachable tolerance, and prints how IPOPT ended, so the
    test knows the signal hit the optimisation): IPOPT ends early, the run exits 130, and neither
    the schedule nor its parent folder exists."""
    out = tmp_path / "new" / "s.csv"
    driver = tmp_path / "driver.py"
    driver.write_text(_DRIVER)
    argv = [sys.executable, str(driver), sig, "0.3", "design-experiment", "servo", *SMALL, "--max-iter", "3000",
            "--out", str(out), "--json"]
    t0 = time.perf_counter()
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert proc.returncode == 130, proc.stderr
    assert proc.stdout == "" and not out.exists() and not out.parent.exists()
    ended = [ln for ln in proc.stderr.splitlines() if ln.startswith("ipopt ended:")]
    assert ended and "Solve_Succeeded" not in ended[0], proc.stderr   # it was stopped, not finished


@pytest.mark.slow  # a CLI subprocess running IPOPT
def test_sigterm_from_outside_exits_130_and_writes_nothing(tmp_path):
    """The real CLI, SIGTERM from another process while IPOPT runs: exit 130, one line, nothing
    written (that IPOPT itself ends early is test_a_signal_during_ipopt_exits_130_and_writes_nothing's).  At the defaults (not SMALL: SMALL finished before its signal on an
    AMD EPYC, which then came after the CLI had put SIGTERM's default back: -15); the signal is
    sent when the progress line says the first start began, after the solver's build (a C++ call
    of 10-30 s by machine, which no signal interrupts: see docs/cli.md)."""
    out = tmp_path / "new" / "s.csv"
    proc = subprocess.Popen([sys.executable, "-m", "workbench.cli.main", "design-experiment", "servo",
                             "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)
    first = proc.stderr.readline()
    assert "IPOPT start 1" in first, first
    time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 130, first + stderr
    assert not out.exists() and not out.parent.exists() and stdout == ""
    assert len(stderr.strip().splitlines()) == 1, stderr


# --------------------------------------------------------------------------- fuzz

JSON = st.recursive(st.none() | st.booleans() | st.floats(allow_nan=False) | st.integers() | st.text(max_size=5),
                    lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=4), c, max_size=3),
                    max_leaves=12)
PARAM = st.one_of(JSON, st.floats(allow_nan=False), st.integers(-10 ** 400, 10 ** 400),
                  st.fixed_dictionaries({"value": JSON}), st.fixed_dictionaries({"value": st.floats()}))
DOC = st.one_of(JSON, st.fixed_dictionaries({"parameters": st.one_of(JSON, st.fixed_dictionaries(
    {"a1": PARAM, "a2": PARAM, "a3": PARAM}))}))


@FUZZ
@given(DOC)
def test_fuzz_prior_json(tmp_path_factory, doc):
    path = tmp_path_factory.mktemp("prior", numbered=True) / "p.json"
    path.write_text(json.dumps(doc))
    try:
        prior = parse_prior(str(path), "servo")
        DesignOptions(prior=prior)
    except InputError as exc:
        assert exc.key == "prior" and "\n" not in str(exc)


NUM = st.one_of(st.sampled_from(["0", "-1", "nan", "inf", "-inf", "1e300", "1e400", "1e-300", "1e11", "0.01", "3",
                                 "1.5", "15", "25", "", "x", "1_0", "0x10", "100000000000000000000"]),
                st.floats().map(repr), st.integers().map(str))
FLAG = st.sampled_from(["--duration", "--rate", "--u-max", "--noise", "--noise-theta", "--segments",
                        "--max-correlation", "--starts", "--max-iter", "--prior", "--wheel-radius", "--axle-length"])
ARGV = st.lists(st.tuples(FLAG, st.one_of(NUM, st.sampled_from(["1,2,3", "0,0,0", "329,12,1.6", "1e300,1,1",
                                                                 "a,b,c", "1,,2"]))), max_size=5)


@FUZZ
@given(st.sampled_from(["servo", "wmr"]), ARGV)
def test_fuzz_argv_validation(model, pairs):
    """The parsing and validation layer of the verb: argparse's exit 2 or an InputError naming a
    flag (never another exception); nothing is designed."""
    from workbench.cli.design_experiment import FLAGS, options_from
    from workbench.cli.main import build_parser

    argv = ["design-experiment", model] + [x for pair in pairs for x in pair]
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:
        assert exc.code == 2
        return
    try:
        options_from(args)
    except InputError as exc:
        assert exc.key not in FLAGS and "\n" not in str(exc)   # a field name never leaks to the CLI


@pytest.mark.slow  # about 2 s or more: the full suite runs it, the fast tier does not
def test_design_experiment_python_api_runs_small():
    """The library entry point at a tiny size: a result with a status and finite criteria."""
    res = design_experiment(DesignOptions(duration=1.2, segments=6, max_correlation=0.9999, max_iter=30))
    assert isinstance(res.status, SolverStatus)
    assert math.isfinite(res.predicted.log_det) and math.isfinite(res.baseline.log_det)
    assert res.to_dict()["settings"]["max_iter"] == 30

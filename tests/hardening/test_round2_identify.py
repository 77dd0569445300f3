"""Issue 25 (hardening, round 2) for ``identify``, ``generate-data`` and the WMR swarm's
``--servo-params`` reader; issue 20's warnings for ``identify``.

Every bad input is one line on stderr, exit 2, nothing written.  The fits these tests do run use
the equation-error method on small files so that they take a fraction of a second.
"""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.hardening.conftest import one_line
from workbench.cli.main import main

DATA = Path(__file__).resolve().parents[2] / "data" / "identification"
GEOM = ["--wheel-radius", "0.033", "--axle-length", "0.12"]
FAST = ["--method", "equation-error", "--no-per-experiment", "--quiet"]


def _servo_csv(path, n=120, t0=0.0, dt=0.04, angle=None, trailing="", extra_rows=()):
    """A servo CSV: a 0.5 V step at t0 + 1 s and a first-order-looking angle."""
    t = t0 + dt * np.arange(n)
    u = np.where(t > t0 + 1.0, 0.5, 0.0)
    a = np.cumsum(u) * 0.3 if angle is None else np.full(n, angle)
    lines = ["t,U,angle"] + [f"{float(ti)!r},{float(ui)},{float(ai)}{trailing}" for ti, ui, ai in zip(t, u, a)] + list(extra_rows)
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def servo(tmp_path):
    return _servo_csv(tmp_path / "servo.csv")


def _refused(argv, capsys, *words):
    line = one_line(main([str(a) for a in argv]), capsys)
    for w in words:
        assert w in line, line
    return line


# --- 1. bounded reading -------------------------------------------------------------------------

@pytest.fixture
def fifo(tmp_path):
    p = tmp_path / "pipe.csv"
    os.mkfifo(p)
    return p


def test_devices_fifos_and_folders_are_refused_by_every_reader(tmp_path, servo, fifo, capsys):
    out = tmp_path / "g.csv"
    cases = [
        (["identify", "/dev/zero"], "/dev/zero", "character device"),
        (["identify", "/dev/urandom"], "/dev/urandom", "character device"),
        (["identify", fifo], str(fifo), "FIFO"),
        (["identify", tmp_path], str(tmp_path), "folder"),
        (["identify", servo, "--validate", fifo], str(fifo), "FIFO"),
        (["identify", DATA / "wmr_ic6.csv", "--geometry", "/dev/zero"], "/dev/zero", "character device"),
        (["identify", DATA / "wmr_ic6.csv", "--geometry", tmp_path], str(tmp_path), "folder"),
        (["identify", DATA / "wmr_ic6.csv", "--geometry", fifo], str(fifo), "FIFO"),
        (["generate-data", "servo", "--schedule", "/dev/zero", "--out", out], "/dev/zero", "character device"),
        (["generate-data", "servo", "--schedule", fifo, "--out", out], str(fifo), "FIFO"),
        (["generate-data", "servo", "--schedule", tmp_path, "--out", out], str(tmp_path), "folder"),
    ]
    for argv, *words in cases:
        _refused(argv, capsys, *words)
    assert not out.exists()


def test_size_cap_is_checked_before_reading(tmp_path, servo, capsys, monkeypatch):
    monkeypatch.setenv("WORKBENCH_MAX_INPUT_BYTES", "100")
    _refused(["identify", servo], capsys, "over the 100-byte cap")


def _deep_json(tmp_path):
    p = tmp_path / "deep.json"
    p.write_text("[" * 5000 + "]" * 5000)
    return p


def test_deep_servo_params_json_is_refused(tmp_path, capsys):
    out = tmp_path / "never"
    _refused(["simulate", "thesis-5.4", "--plant", "actuated", "--servo-params", _deep_json(tmp_path), "--out", out,
              "--quiet"], capsys, "servo-params", "nested more than 64")
    assert not out.exists()


_MEASURE = """
import resource, subprocess, sys, time
t0 = time.monotonic()
r = subprocess.run([sys.executable, "-m", "workbench", *sys.argv[1:]], capture_output=True, text=True, timeout=120)
print(r.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, time.monotonic() - t0)
print(r.stderr.strip())
"""


@pytest.mark.slow  # a memory-capped CLI subprocess per case
@pytest.mark.parametrize("case", ["zero", "urandom", "fifo", "geometry", "deep"])
def test_refused_at_once_with_little_memory(tmp_path, case):
    """Issue 25: /dev/zero, a FIFO and a 5000-deep JSON are refused at once, memory under 500 MB
    (maxrss of a fresh child, measured by a fresh parent so no other child counts)."""
    if case == "fifo":
        os.mkfifo(tmp_path / "p.csv")
    argv = {"zero": ["identify", "/dev/zero"], "urandom": ["identify", "/dev/urandom"],
            "fifo": ["identify", str(tmp_path / "p.csv")],
            "geometry": ["identify", str(DATA / "wmr_ic6.csv"), "--geometry", "/dev/zero"],
            "deep": ["simulate", "thesis-5.4", "--plant", "actuated", "--servo-params",
                     str(_deep_json(tmp_path)), "--out", str(tmp_path / "o"), "--quiet"]}[case]
    p = subprocess.run([sys.executable, "-c", _MEASURE, *argv], capture_output=True, text=True, timeout=180)
    first, err = p.stdout.split("\n", 1)
    code, rss_kb, seconds = first.split()
    assert int(code) == 2 and err.strip().count("\n") == 0 and "Traceback" not in err, err
    assert int(rss_kb) < 500 * 1024, rss_kb
    assert float(seconds) < 60  # refused at once: the time is the interpreter's start, not reading


# --- 2. the geometry TOML -------------------------------------------------------------------------

@pytest.mark.parametrize("text, words", [
    ("geometry = 5\n", ("geometry", "expected a [geometry] table")),
    ("geometry = [0.03, 0.1]\n", ("geometry", "table")),
    ("wheel_radius = true\naxle_length = 0.1\n", ("wheel_radius", "bool")),
    ("wheel_radius = \"0.03\"\naxle_length = 0.1\n", ("wheel_radius", "str")),
    ("wheel_radius = 0.03\naxle_length = [0.1]\n", ("axle_length", "list")),
    ("wheel_radius = -0.03\naxle_length = 0.1\n", ("wheel_radius_right", "positive")),
    ("wheel_radius = 0\naxle_length = 0.1\n", ("wheel_radius_right", "positive")),
    ("wheel_radius = inf\naxle_length = 0.1\n", ("wheel_radius_right", "positive")),
    ("wheel_radius = nan\naxle_length = 0.1\n", ("wheel_radius_right", "positive")),
    ("wheel_radius = 0.03\naxle_length = 1e300\n", ("axle_length", "supported range")),
    ("wheel_radius = 0.03\naxle_length = 1e-300\n", ("axle_length", "supported range")),
    ("wheel_radius = 0.03\n", ("geometry", "axle-length")),
    ("wheel_radius = 0.03\naxle_length = 0.1\ncolour = 1\n", ("colour", "unknown geometry key")),
    ("axle_length = 0.1\n[geometry]\nwheel_radius = 0.03\n", ("axle_length", "not both")),
    ("wheel_radius = 0.03\naxle_length = 0.1\n[x]\n" + "a = [" * 100 + "]" * 100 + "\n", ("TOML",)),
    ("wheel_radius = ", ("not valid TOML",)),
])
def test_bad_geometry_files(tmp_path, capsys, text, words):
    g = tmp_path / "g.toml"
    g.write_text(text)
    _refused(["identify", DATA / "wmr_ic6.csv", "--geometry", g, "--quiet"], capsys, *words)


@pytest.mark.parametrize("flag, value, key", [
    ("--wheel-radius", "-0.03", "wheel_radius_right"), ("--wheel-radius", "0", "wheel_radius_right"),
    ("--wheel-radius", "inf", "wheel_radius_right"), ("--axle-length", "nan", "axle_length"),
    ("--axle-length", "1e300", "axle_length"), ("--wheel-radius-left", "-1", "wheel_radius_left")])
def test_bad_geometry_flags(capsys, flag, value, key):
    argv = ["identify", DATA / "wmr_ic6.csv", "--wheel-radius", "0.033", "--axle-length", "0.12", flag, value]
    assert _refused(argv, capsys).startswith(f"workbench identify: error: {key}:")


def test_good_geometry_table_is_read(tmp_path):
    from workbench.identification import make_geometry

    g = tmp_path / "g.toml"
    g.write_text("[geometry]\nwheel_radius_right = 0.03\nwheel_radius_left = 0.031\naxle_length = 0.12\n")
    assert make_geometry(toml_file=g).as_list() == [0.03, 0.031, 0.12]
    assert make_geometry(axle_length=0.2, toml_file=g).L == 0.2  # an explicit option overrides the file


# --- 3. degenerate data and extreme options ------------------------------------------------------

def test_degenerate_data_files(tmp_path, capsys):
    cases = [
        (_servo_csv(tmp_path / "flat.csv", angle=1.0), ("angle", "never change")),
        (_servo_csv(tmp_path / "tiny.csv", dt=1e-300), ("t", "1e-06")),
        (_servo_csv(tmp_path / "neg.csv", t0=-100.0), ("t", "negative time")),
        (_servo_csv(tmp_path / "late.csv", t0=1e12), ("t", "longest supported")),
        (_servo_csv(tmp_path / "extra.csv", extra_rows=["99,0.5,1,7"]), ("extra.csv", "line 122")),
        (_servo_csv(tmp_path / "first.csv", trailing=",7"), ("first.csv", "line 2 has more cells than the header")),
    ]
    big = tmp_path / "bigU.csv"
    big.write_text(_servo_csv(tmp_path / "b.csv").read_text().replace(",0.5,", ",1e300,", 1))
    cases.append((big, ("U", "beyond the supported magnitude")))
    for path, words in cases:
        _refused(["identify", path, *FAST], capsys, *words)


def test_every_row_ending_with_a_comma_is_read(tmp_path, capsys):
    """pandas took the first column as the index: a TypeError in data.py."""
    from workbench.identification import load_data

    plain = load_data(_servo_csv(tmp_path / "a.csv"))
    trailing = load_data(_servo_csv(tmp_path / "b.csv", trailing=","))
    assert np.array_equal(plain.experiments[0].t, trailing.experiments[0].t)
    assert np.array_equal(plain.experiments[0].y, trailing.experiments[0].y)
    assert main(["identify", str(tmp_path / "b.csv"), *FAST]) == 0


def test_wmr_csv_with_mixed_column_types(tmp_path, capsys):
    """The fuzz case of issue 25 (a TypeError: can only concatenate str): a text cell in a WMR
    file whose rows end with a comma names its column and row."""
    lines = (DATA / "wmr_ic6.csv").read_text().splitlines()
    head, rows = lines[0], [r + "," for r in lines[1:200]]
    cells = rows[5].split(",")
    cells[3] = "abc"
    rows[5] = ",".join(cells)
    f = tmp_path / "mixed.csv"
    f.write_text("\n".join([head] + rows) + "\n")
    _refused(["identify", f, *GEOM, *FAST], capsys, "x", "non-numeric value 'abc'", "row 7")


@pytest.mark.parametrize("extra, words", [
    (["--initial", "a1=1e300"], ("--initial a1", "0 < a1 <= 10000")),
    (["--initial", "a1=0,a2=0,a3=0"], ("--initial a1", "without gain")),
    (["--initial", "a2=-5"], ("--initial a2", "unstable")),
    (["--initial", "a3=5000"], ("--initial a3", "|a3|")),
    (["--fix", "a1=-1"], ("--fix a1", "backwards")),
    (["--epsilon", "1e300"], ("--epsilon", "smoothing widths")),
    (["--epsilon", "1e-300"], ("--epsilon", "smoothing widths")),
    (["--epsilon", "0"], ("--epsilon", "positive")),
    (["--shooting", "multiple", "--interval", "1e-9"], ("--interval", "sample period")),
    (["--shooting", "multiple", "--interval", "1e9"], ("--interval", "longest experiment")),
    (["--shooting", "multiple", "--interval", "0.01"], ("--interval", "sample period (0.04 s)")),
])
def test_extreme_identify_options(servo, capsys, extra, words):
    _refused(["identify", servo, "--quiet", "--no-per-experiment", *extra], capsys, *words)


def test_flags_of_the_other_model_are_refused(servo, capsys):
    _refused(["identify", servo, *GEOM, "--quiet"], capsys, "--wheel-radius", "servo data")
    _refused(["identify", servo, "--geometry", DATA / "wmr_geometry.toml", "--quiet"], capsys, "--geometry")
    _refused(["identify", DATA / "wmr_ic6.csv", *GEOM, "--output", "omega", "--quiet"], capsys, "--output", "WMR data")


def test_missing_values_print_as_a_dash():
    """A report line formatted a missing standard error: TypeError on None.__format__."""
    from workbench.cli.identify import format_table

    doc = {"model": "servo", "method": "output-error", "settings": {"shooting": "single"},
           "data": {"experiments": ["1"], "samples": 10, "sample_time_median": None, "gaps": {
               "1": {"missing_frames": 2, "count": 1, "longest": None}}},
           "robust": {"delta": 1.345, "downweighted_frames": 1, "frames": 10, "outlier_threshold_sigma": 3.0,
                      "outliers": [{"experiment": "1", "t": None, "channel": "angle", "residual": None}]},
           "parameters": {"a1": {"value": None, "std_error": None, "ci95": [None, None]}},
           "averaged": {}, "equation_error": None,
           "fit": {"nrmse": None, "residual_rms": None, "per_experiment": {"1": {"n": 10, "nrmse": None,
                                                                               "residual_rms": None}}},
           "validation": {"source": "v.csv", "nrmse": None, "residual_rms": None},
           "identifiability": {"names": ["a1"], "correlation": [[None]], "condition_number": None, "warnings": []}}
    text = format_table(doc)
    assert "NRMSE -" in text and "condition number -" in text and "None" not in text


# --- 4. generate-data -----------------------------------------------------------------------------

@pytest.mark.parametrize("argv, words", [
    (["servo", "--experiment", "IC1", "--seed", "-1"], ("--seed", "2**64")),
    (["servo", "--experiment", "IC1", "--seed", str(2 ** 64)], ("--seed", "2**64")),
    (["servo", "--experiment", "IC1", "--wheel-radius", "0.03", "--axle-length", "0.1"], ("--wheel-radius", "WMR only")),
    (["servo", "--experiment", "IC1", "--axle-length", "0.1"], ("--axle-length", "WMR only")),
    (["servo", "--experiment", "IC1", "--geometry", "g.toml"], ("--geometry", "WMR only")),
    (["servo", "--experiment", "IC1", "--noise-theta", "0.1"], ("--noise-theta", "WMR only")),
    (["wmr", "--experiment", "IC4", *GEOM, "--motor", "left"], ("--motor", "servo only")),
    (["wmr", "--experiment", "IC4", *GEOM, "--output", "omega"], ("--output", "servo only")),
    (["servo", "--experiment", "IC1", "--set", "a1=0"], ("--set a1", "without gain")),
    (["servo", "--experiment", "IC1", "--set", "a2=-100"], ("--set a2", "unstable")),
    (["servo", "--experiment", "IC1", "--set", "a1=1e300"], ("--set a1", "cap")),
    (["servo", "--experiment", "IC1", "--set", "a3=1e300"], ("--set a3", "|a3|")),
    (["wmr", "--experiment", "IC4", *GEOM, "--set", "a1_L=-3"], ("--set a1_L", "backwards")),
    (["servo", "--experiment", "IC1", "--noise", "1e300"], ("--noise", "noise cap")),
    (["wmr", "--experiment", "IC4", *GEOM, "--noise-theta", "1e3"], ("--noise-theta", "noise cap")),
    (["servo", "--experiment", "step:1e300"], ("--experiment", "100 V")),
    (["wmr", "--experiment", "step:0.5,-1e9", *GEOM], ("--experiment", "100 V")),
    (["servo", "--experiment", "IC1", "--rate", "0.001", "--duration", "10000"], ("--rate", "RK4 substeps")),
    (["servo", "--experiment", "IC1", "--rate", "1e7"], ("--duration", "1.5e+08 samples")),
    (["servo", "--experiment", "IC1", "--duration", "1e9"], ("--duration", "samples")),
    (["servo", "--experiment", "IC1", "--rate", "2", "--duration", "1e5"], ("--rate", "steps")),
    (["servo", "--experiment", "IC1", "IC2", "IC3", "--duration", "30000"], ("--experiment", "2.25e+06 samples")),
])
def test_generate_data_refusals(tmp_path, capsys, argv, words):
    out = tmp_path / "out.csv"
    argv = [a if a != "g.toml" else str(DATA / "wmr_geometry.toml") for a in argv]
    _refused(["generate-data", *argv, "--out", out, "--quiet"], capsys, *words)
    assert not out.exists()


@pytest.mark.parametrize("rows, words", [
    ("0,0.5\n1e12,0\n", ("t", "1e+07")),                 # the ArrayMemoryError of 182 TiB
    ("0,0.5\n1e6,0\n", ("--schedule", "2.5e+07 samples")),  # refused with the estimate
    ("0,1e300\n10,0\n", ("U", "input cap")),
    ("0,0.5\n10,0,4\n", ("line 3",)),
    ("0,0.5\n10\n", ("finite number",)),
])
def test_schedule_sizes_and_levels(tmp_path, capsys, rows, words):
    s = tmp_path / "s.csv"
    s.write_text("t,U\n" + rows)
    out = tmp_path / "out.csv"
    _refused(["generate-data", "servo", "--schedule", s, "--out", out, "--quiet"], capsys, *words)
    assert not out.exists()


def test_generate_data_still_writes_and_returns_via_finish(tmp_path, capsys):
    out = tmp_path / "ok.csv"
    assert main(["generate-data", "servo", "--experiment", "IC1", "--duration", "8", "--out", str(out), "--quiet",
                 "--strict", "--seed", str(2 ** 64 - 1), "--set", "a3=0"]) == 0
    assert out.exists() and "truth a1=329.282" in capsys.readouterr().out


def test_chunked_simulation_matches_one_trajectory():
    """The chunked simulation (a Python loop between compiled calls, so that SIGTERM is honoured)
    is the same RK4 recursion as the single trajectory function: equal to rounding."""
    from workbench.identification.simulate import trajectory_function
    from workbench.identification.synthetic import CHUNK_SAMPLES, _simulate

    n = 2 * CHUNK_SAMPLES + 37
    t = np.arange(n) / 25.0
    u = np.where(t > 5, 0.5, 0.0)[None, :]
    p, q = [329.2818, 12.0678, -1.6637], [0.3]
    one = np.asarray(trajectory_function("servo", "angle", n, 80, jacobian=False)(p, q, [], 1e-3, u, np.full((1, n), 0.04)))
    chunked = _simulate("servo", "angle", p, q, [], 1e-3, u, 0.04, 80)
    assert np.allclose(chunked, one, rtol=0, atol=1e-12 * max(1.0, np.abs(one).max()))


def _cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process (Linux /proc)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.slow
def test_generate_data_honours_sigterm(tmp_path):
    """A long generation ignored SIGTERM (one compiled call over the experiment): now exit 130
    within a few seconds, nothing written."""
    import threading

    out = tmp_path / "long.csv"
    p = subprocess.Popen([sys.executable, "-m", "workbench", "generate-data", "wmr", "--experiment", "IC4", *GEOM,
                          "--duration", "20000", "--out", str(out)], stderr=subprocess.PIPE)
    seen = []
    reader = threading.Thread(target=lambda: seen.extend(iter(lambda: p.stderr.read(1), b"")), daemon=True)
    reader.start()
    # inside the experiment's simulation: the process has used 2 s of CPU past its imports (about
    # 1-3 s) -- its first progress line comes only after the first experiment, 20 000 s long
    deadline = time.monotonic() + 60
    while _cpu_seconds(p.pid) < 4 and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.1)
    t0 = time.monotonic()
    p.send_signal(signal.SIGTERM)
    p.wait(timeout=60)
    reader.join(timeout=5)
    assert p.returncode == 130, b"".join(seen)
    assert time.monotonic() - t0 < 5
    assert not out.exists()


# --- 5. servo parameters of the WMR swarm --------------------------------------------------------

def _servo_params(tmp_path, **values):
    from workbench.systems import wmr_swarm as W

    doc = {"model": "wmr", "parameters": {k: {"value": values.get(k, v)} for k, v in W.TABLE_9.items()}}
    f = tmp_path / "servo.json"
    f.write_text(json.dumps(doc))
    return f


@pytest.mark.parametrize("values, words", [
    ({"a1_R": 0}, ("a1_R", "without gain")),
    ({"a1_L": -20}, ("a1_L", "backwards")),
    ({"a2_R": -100}, ("a2_R", "unstable")),
    ({"a1_R": 1e300}, ("a1_R", "cap")),
    ({"a3_L": 1e6}, ("a3_L", "|a3_L|")),
    ({"a2_L": True}, ("a2_L", "must be a number")),
    ({"a2_L": "12"}, ("a2_L", "must be a number")),
    ({"a2_L": [1]}, ("a2_L", "must be a number")),
])
def test_servo_params_physical_limits(tmp_path, capsys, values, words):
    out = tmp_path / "never"
    _refused(["simulate", "thesis-5.4", "--plant", "actuated", "--servo-params", _servo_params(tmp_path, **values),
              "--out", out, "--quiet"], capsys, "servo-params", *words)
    assert not out.exists()


def test_servo_params_devices_and_fifos(tmp_path, fifo, capsys):
    for f, words in (("/dev/zero", "character device"), (fifo, "FIFO"), (tmp_path, "folder")):
        _refused(["simulate", "thesis-5.4", "--plant", "actuated", "--servo-params", f, "--out", tmp_path / "o",
                  "--quiet"], capsys, "servo-params", words)


def test_servo_params_of_table_9_are_accepted(tmp_path):
    """Table 9's own values (negative a3, ERRATA 11) stay accepted: see ServoLimits."""
    from tests.wmr.test_system import scenario
    from workbench.models import wmr as wmr_model
    from workbench.systems import wmr_swarm as W

    sc = scenario("thesis-5.4", **{"wmr.servo_params": str(_servo_params(tmp_path)), "wmr.plant": "actuated"})
    assert sc.wmr.servo == tuple(W.TABLE_9[k] for k in wmr_model.PARAMETERS)


# --- 6. warnings ------------------------------------------------------------------------------------

def test_identify_warnings_are_run_warnings(tmp_path, capsys):
    """Issue 20: servo_ic1_ic2.csv is unidentifiable (a +/-0.5 V pair, ERRATA 11): warnings on
    stderr with their code, in the JSON, exit 3 under --strict and 0 without."""
    argv = ["identify", str(DATA / "servo_ic1_ic2.csv"), *FAST, "--json"]
    assert main(argv) == 0
    cap = capsys.readouterr()
    doc = json.loads(cap.out)
    codes = {w["code"] for w in doc["warnings"]}
    assert "unidentifiable" in codes
    assert doc["identifiability"]["warnings"]  # the strings stay where tests and scripts read them
    assert all(w["message"] in doc["identifiability"]["warnings"] for w in doc["warnings"]
               if w["code"] == "unidentifiable")
    lines = [ln for ln in cap.err.splitlines() if ln.strip()]
    assert lines and all(ln.startswith("workbench identify: warning [") for ln in lines)
    assert len(lines) == len(doc["warnings"])
    assert main(argv + ["--strict"]) == 3


def test_data_quality_warnings(tmp_path, capsys):
    f = _servo_csv(tmp_path / "holes.csv", extra_rows=["", "9,,1"])
    lines = f.read_text().splitlines()
    del lines[40:43]  # three dropped frames
    f.write_text("\n".join(lines) + "\n")
    assert main(["identify", str(f), *FAST, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    quality = [w["message"] for w in doc["warnings"] if w["code"] == "data_quality"]
    assert any("dropped 1 row" in m for m in quality) and any("dropped frames" in m for m in quality), quality

"""SPEC parser, and bad input: one line on stderr, exit code 2, nothing computed."""


import pytest

from workbench.errors import InputError
from workbench.feasibility import parse_spec


def test_linspace_and_lists():
    assert parse_spec("5:20:7") == (5.0, 7.5, 10.0, 12.5, 15.0, 17.5, 20.0)
    assert parse_spec("5:20:2") == (5.0, 20.0)
    assert parse_spec(" 7:9:1 ") == (7.0,)
    assert parse_spec("5,20") == (5.0, 20.0)
    assert parse_spec("12.5") == (12.5,)
    assert parse_spec("20:5:4") == (20.0, 15.0, 10.0, 5.0)


@pytest.mark.parametrize("text, words", [
    ("", "empty"), ("5:20", "start:stop:count"), ("5:20:7:1", "start:stop:count"), ("a:20:3", "not a number"),
    ("5:20:x", "whole number"), ("5:20:2.5", "whole number"), ("5:20:0", ">= 1"), ("5:20:-3", ">= 1"),
    ("5,,20", "empty item"), ("5,x", "not a number"), ("5,5", "repeated"), ("0,5", "> 0"), ("-5:20:3", "> 0"),
    ("5,nan", "finite"), ("5:inf:3", "finite"), ("5:5:3", "repeats"),
])
def test_bad_spec(text, words):
    with pytest.raises(InputError) as e:
        parse_spec(text, "--T", "T")
    assert e.value.key == "--T" and words in e.value.message


def _one_line_exit_2(rc, out, err):
    assert rc == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.slow  # a CLI subprocess per case
@pytest.mark.parametrize("args, words", [
    (["--T", "5:20"], "--T"),
    (["--J", "5:20:0"], "count must be >= 1"),
    (["--T", "0,5"], "T must be > 0"),
    (["--J=-1,5"], "J must be > 0"),
    (["--T", "5,x"], "not a number"),
    (["--u-upper", "-3"], "--u-upper"),
    (["--workers", "0"], "--workers"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "not allowed with"),
    (["--resume", "--force"], "--resume"),
    (["--t-settle", "10"], "leaves no transient window"),  # t_ss of thesis-3.4 is 10 s
    (["--t-settle", "-1"], "--t-settle"),
    (["--resolution", "0"], "--resolution"),
])
def test_cli_bad_input(cli, tmp_path, args, words):
    line = _one_line_exit_2(*cli("--grid", "--out", str(tmp_path / "o"), *args))
    assert words in line
    assert not (tmp_path / "o" / "feasibility.csv").exists()


@pytest.mark.slow  # CLI subprocesses
def test_cli_needs_no_grid(cli, tmp_path):
    """--grid is an accepted no-op (issue 21): without it the checks run as with it -- here the
    bad --u-upper is the error, not a missing --grid -- and with it nothing changes."""
    for extra in ((), ("--grid",)):
        line = _one_line_exit_2(*cli("--T", "5", "--J", "5", "--u-upper", "-3", "--out", str(tmp_path / "o"), *extra))
        assert "--u-upper" in line and "--grid" not in line
    assert not (tmp_path / "o").exists()


@pytest.mark.slow  # a CLI subprocess waiting on a scheduler
def test_scheduler_nobody_answers_is_a_one_line_error(cli, tmp_path):
    line = _one_line_exit_2(*cli("--grid", "--T", "5", "--J", "5", "--out", str(tmp_path / "o"),
                                 "--scheduler", "tcp://127.0.0.1:1", timeout=60))
    assert "no Dask scheduler answered" in line
    assert not (tmp_path / "o").exists()


def test_scheduler_connection_gives_up_within_10_s(monkeypatch):
    """The issue's "fail within 10 s" rests on the timeout handed to distributed.Client:
    checked on the mechanism rather than with a wall-clock assert."""
    import distributed

    from workbench import executors

    seen = {}

    def fake_client(address, timeout=None, **kw):
        seen["timeout"] = timeout
        raise OSError("nobody there")

    monkeypatch.setattr(distributed, "Client", fake_client)
    with pytest.raises(InputError) as exc:
        with executors.dask_executor("tcp://127.0.0.1:1"):
            pass
    assert exc.value.key == "--scheduler"
    assert seen["timeout"] is not None and 0 < seen["timeout"] <= 10


@pytest.mark.slow  # three CLI subprocesses
def test_existing_results_are_not_overwritten(cli, tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "feasibility.csv").write_text("keep me\n")
    line = _one_line_exit_2(*cli("--grid", "--T", "5", "--J", "5", "--out", str(out)))
    assert "run.json" in line  # no run wrote it: neither --resume nor --force touches it
    for flag in ("--resume", "--force"):
        line = _one_line_exit_2(*cli("--grid", "--T", "5", "--J", "5", "--out", str(out), flag))
        assert "run.json" in line
    assert (out / "feasibility.csv").read_text() == "keep me\n"

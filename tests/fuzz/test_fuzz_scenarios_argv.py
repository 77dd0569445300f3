"""Fuzz: ``workbench scenarios`` argv (generated actions, names and flags, issue 25's "every
verb's argv").  Each example exits 0 (a listing, or a built-in shown) or 2 with one line (argparse's
usage, or an InputError naming NAME), never another exception, and writes nothing in its working
folder.  ``WORKBENCH_FUZZ_LONG=1`` runs 10 000 examples."""

import contextlib
import io
import os

from hypothesis import given, settings
from hypothesis import strategies as st

from tests.fuzz.conftest import FUZZ, LONG
from workbench.cli.main import main
from workbench.config.scenario import builtin_scenarios

NAMES = [s.name for s in builtin_scenarios()]
WORDS = st.sampled_from(["list", "show", "", "-", "--", "x" * 300, "../etc/passwd", "thesis-3.4.toml", "/dev/zero",
                         "THESIS-3.4", "thesis 3.4", "\u00e9", "--json", "--quiet", "--strict", "--help-me", "-j"])


@settings(FUZZ, max_examples=10_000 if LONG else 40)
@given(st.lists(st.one_of(WORDS, st.sampled_from(NAMES), st.text(max_size=12)), max_size=4))
def test_scenarios_argv(tmp_path_factory, words):
    work = tmp_path_factory.mktemp("cwd")
    here = os.getcwd()
    os.chdir(work)
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(["scenarios", *words])
            except SystemExit as exc:  # argparse: a usage error
                code = exc.code
    finally:
        os.chdir(here)
    text = err.getvalue()
    assert code in (0, 2, 3), (words, code, text)
    assert "Traceback" not in text, text
    if code == 2 and "usage:" not in text:
        assert len(text.strip().splitlines()) == 1, text
    if code == 0:
        assert out.getvalue().strip(), words
    assert not any(work.iterdir()), words


def test_an_echoed_control_character_keeps_the_error_on_one_line(capsys):
    """Found by the long run: argparse echoed ``\\x1e`` (a line boundary for ``str.splitlines``)
    raw.  Every error line escapes what is not printable (workbench.errors.one_line)."""
    from workbench.errors import InputError, one_line

    assert one_line("a\nb\x1ec\u2028d \u00e9\tx") == "a\\nb\\x1ec\\u2028d \u00e9\\tx"
    assert str(InputError("k\x85", "v\r")) == "k\\x85: v\\r"
    try:
        code = main(["scenarios", "list", "list", "\x1e0"])
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "\\x1e0" in err, err

"""Issue 25 (hardening, round 2): output locations, devices, and never destroying what a run did
not make.

Every case is an :class:`~workbench.errors.InputError` naming the flag (exit 2, one line, no
traceback) found before anything is computed, with nothing written.  Device nodes and FIFOs are
made in a temporary folder (``os.mknod`` / ``os.mkfifo``), never the machine's own ``/dev/null``.
The tests run as root, which ignores permission bits: the read-only folder is checked in a child
whose capabilities ``setpriv`` drops (skipped where there is no ``setpriv``).
"""

import json
import os
import shutil
import stat
import subprocess
import sys

import pytest

from tests.hardening.conftest import SHORT, leftovers, one_line
from workbench.cli.main import main
from workbench.errors import InputError
from workbench.io import FILES_ENTRY, RUN_RECORD, OutputFolder, atomic_write_text, check_output_file

FEAS = ["feasibility", "--grid", "--T", "5", "--J", "5", "--workers", "1", "--no-plots", "--quiet",
        "--set", "t_final=0.5"]


def simulate(*args):
    return main(["simulate", *args, *SHORT])


def make_node(folder, name="null"):
    """A character device like /dev/null (major 1, minor 3), made here, not the machine's."""
    path = folder / name
    try:
        os.mknod(path, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except PermissionError:  # pragma: no cover - not root
        pytest.skip("mknod needs root")
    return path


def is_node(path):
    return stat.S_ISCHR(os.lstat(path).st_mode)


# --------------------------------------------------------------------------- locations
LONG = "a" * 300


@pytest.mark.parametrize("out, words", [
    ("", "empty path"),
    (LONG, "300 bytes"),
    (f"x/{LONG}/y", "300 bytes"),
    ("/".join(["d" * 200] * 25), "at most 4095"),
    ("/proc/x", "/proc/x"),
])
def test_bad_out_text_is_refused_by_every_verb(tmp_path, capsys, monkeypatch, out, words):
    """``simulate --out ''`` wrote into the current folder's check (".") and a 300-character name
    exited 1 with "File name too long"."""
    monkeypatch.chdir(tmp_path)
    for argv in (["simulate", "--out", out, *SHORT],
                 ["generate-data", "servo", "--experiment", "IC1", "--out", out],
                 [*FEAS, "--out", out]):
        line = one_line(main(argv), capsys)
        assert "--out" in line and words in line, (argv[0], line)
    assert list(tmp_path.iterdir()) == []  # nothing written, not even a parent


def test_identify_report_empty_is_refused(tmp_path, capsys):
    """``identify --report ''`` was taken as "no report" (an empty string is false)."""
    from workbench.io import check_location

    with pytest.raises(InputError, match="empty path"):
        check_location("", "--report")
    with pytest.raises(InputError, match="--report"):
        OutputFolder("", key="--report")


def test_out_on_a_file_under_a_file_and_on_a_folder(tmp_path, capsys):
    f = tmp_path / "f"
    f.write_text("keep")
    for out, words in ((f, "regular file, not a folder"), (f / "sub", "not a folder")):
        assert words in one_line(simulate("--out", str(out), "--force"), capsys)
    for out, words in ((tmp_path, "a folder, not a file"), (f / "sub.csv", "not a folder")):
        line = one_line(main(["generate-data", "servo", "--experiment", "IC1", "--out", str(out), "--force"]), capsys)
        assert words in line
    assert f.read_text() == "keep" and sorted(p.name for p in tmp_path.iterdir()) == ["f"]


@pytest.mark.slow  # a child interpreter that loads every verb (about 12 s)
@pytest.mark.skipif(shutil.which("setpriv") is None, reason="needs setpriv to drop root's capabilities")
def test_read_only_folder_is_refused_before_computing(tmp_path):
    """``--out`` in a read-only folder: root ignores the mode, so the child runs without
    capabilities (setpriv), as any user would."""
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    nocaps = ["setpriv", "--inh-caps=-all", "--bounding-set=-all", "--", sys.executable, "-c"]
    cases = [["simulate", "--out", str(ro / "sub"), *SHORT], ["simulate", "--out", str(ro), *SHORT],
             ["generate-data", "servo", "--experiment", "IC1", "--out", str(ro / "a.csv")],
             [*FEAS, "--out", str(ro / "map")]]
    script = ("import json, sys; from workbench.cli.main import main; "
              f"print(json.dumps([main(a) for a in {cases!r}]))")  # one interpreter for every case
    p = subprocess.run([*nocaps, script], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    if p.returncode != 0 and "Operation not permitted" in p.stderr:  # pragma: no cover - no capability control
        pytest.skip("setpriv cannot drop capabilities here")
    lines = p.stderr.strip().splitlines()
    assert json.loads(p.stdout) == [2] * len(cases), p.stderr
    assert len(lines) == len(cases) and all("Permission denied" in line for line in lines), p.stderr
    assert list(ro.iterdir()) == []


# --------------------------------------------------------------------------- devices, FIFOs, links
def test_a_device_node_is_never_replaced_even_with_force(tmp_path, capsys):
    """``generate-data servo --experiment IC1 --out /dev/null --force`` as root replaced the
    machine's /dev/null with a regular file."""
    node = make_node(tmp_path)
    line = one_line(main(["generate-data", "servo", "--experiment", "IC1", "--out", str(node), "--force"]), capsys)
    assert "character device" in line and "--out" in line
    assert is_node(node)
    line = one_line(simulate("--out", str(node), "--force"), capsys)
    assert "character device" in line and is_node(node)
    line = one_line(main([*FEAS, "--out", str(node), "--force"]), capsys)
    assert "character device" in line and is_node(node)


@pytest.mark.parametrize("make", ["node", "fifo", "link_to_node", "link_to_fifo", "socket", "dangling"])
def test_check_output_file_refuses_what_is_not_a_regular_file(tmp_path, make):
    target = tmp_path / "t"
    if make in ("node", "link_to_node"):
        target = make_node(tmp_path, "t")
    elif make in ("fifo", "link_to_fifo"):
        os.mkfifo(target)
    elif make == "socket":
        import socket

        s = socket.socket(socket.AF_UNIX)
        s.bind(str(target))
        s.close()
    path = target
    if make.startswith("link") or make == "dangling":
        path = tmp_path / "link"
        os.symlink(target, path)
    for force in (False, True):
        with pytest.raises(InputError) as exc:
            check_output_file(path, force=force)
        assert exc.value.key == "--out" and str(path) in exc.value.message
        # the atomic writer itself refuses too (the last guard, whatever the caller checked)
        with pytest.raises(InputError):
            atomic_write_text(path, "x")
    if make != "dangling":
        assert not stat.S_ISREG(os.stat(target).st_mode)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_link_to_a_regular_file_replaces_the_file_it_names(tmp_path):
    """Like a shell's ``>``: the link stays, the file it names gets the result (with --force)."""
    real = tmp_path / "real.csv"
    real.write_text("old")
    link = tmp_path / "link.csv"
    os.symlink(real, link)
    with pytest.raises(InputError, match="--force"):
        check_output_file(link)
    assert check_output_file(link, force=True) == real.resolve()
    atomic_write_text(link, "new")
    assert link.is_symlink() and real.read_text() == "new"


def test_output_folder_refuses_devices_and_fifos_by_name(tmp_path):
    node = make_node(tmp_path)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    link = tmp_path / "link"
    os.symlink(fifo, link)
    for path, words in ((node, "character device"), (fifo, "FIFO"), (link, "FIFO")):
        for force in (False, True):
            with pytest.raises(InputError, match=words):
                OutputFolder(path, force=force)
    assert is_node(node) and stat.S_ISFIFO(os.stat(fifo).st_mode)


# --------------------------------------------------------------------------- never destroy
def test_the_data_loss_sequence_leaves_precious_txt(tmp_path, capsys, monkeypatch):
    """``mkdir mine; echo notes > mine/precious.txt``; ``feasibility --out mine`` suggested
    --resume; ``--resume`` wrote run.json into it; ``simulate --out mine --force`` then deleted
    precious.txt."""
    monkeypatch.chdir(tmp_path)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "precious.txt").write_text("notes\n")
    line = one_line(main([*FEAS, "--out", "mine"]), capsys)
    assert "no run.json" in line and "--resume" not in line
    line = one_line(main([*FEAS, "--out", "mine", "--resume"]), capsys)
    assert "no run.json" in line
    line = one_line(main([*FEAS, "--out", "mine", "--force"]), capsys)
    assert "run.json" in line
    line = one_line(simulate("--out", "mine", "--force"), capsys)
    assert "run.json" in line
    assert [p.name for p in mine.iterdir()] == ["precious.txt"]
    assert (mine / "precious.txt").read_text() == "notes\n"


def test_force_refuses_a_run_folder_holding_a_file_the_run_did_not_write(tmp_path, capsys):
    """``--force`` replaced a run folder whole, with a notes.txt the user had put beside the CSVs."""
    out = tmp_path / "run"
    assert simulate("--out", str(out)) == 0
    record = json.loads((out / RUN_RECORD).read_text())
    written = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file() and p.name != RUN_RECORD)
    assert sorted(record[FILES_ENTRY]) == written and written  # run.json lists what the run wrote
    (out / "notes.txt").write_text("mine")
    (out / "extra").mkdir()
    capsys.readouterr()
    line = one_line(simulate("--out", str(out), "--force"), capsys)
    assert "notes.txt" in line and "extra/" in line
    assert (out / "notes.txt").read_text() == "mine" and sorted(
        p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file() and p.name != RUN_RECORD) == sorted(
        [*written, "notes.txt"])
    (out / "notes.txt").unlink()
    (out / "extra").rmdir()
    assert simulate("--out", str(out), "--force") == 0  # only the run's files: replaced
    assert not leftovers(tmp_path)


def test_force_refuses_a_run_folder_whose_record_lists_no_files(tmp_path):
    """A run.json of an older workbench lists no files: the run's cannot be told from the user's."""
    out = tmp_path / "old"
    out.mkdir()
    (out / RUN_RECORD).write_text('{"command": "workbench simulate"}')
    (out / "swarm.csv").write_text("t\n")
    with pytest.raises(InputError, match="does not list the files"):
        OutputFolder(out, force=True)
    assert (out / "swarm.csv").exists()


def test_resume_keeps_the_users_files_and_force_then_names_them(tmp_path):
    """An in-place run (a map) records its files as patterns; a file the user adds to the folder
    survives a later --force attempt, which names it."""
    out = tmp_path / "map"
    with OutputFolder(out) as folder:
        folder.open_in_place(files=("feasibility.csv", "points/*.csv"))
        (out / "feasibility.csv").write_text("x\n")
        (out / "points").mkdir()
        (out / "points" / "5_5.csv").write_text("x\n")
    (out / "notes.txt").write_text("mine")
    (out / "points" / "mine.txt").write_text("mine")
    with OutputFolder(out, keep=True) as folder:  # --resume: nothing deleted, the files carried on
        folder.open_in_place(files=("fit.json",))
    record = json.loads((out / RUN_RECORD).read_text())
    assert record[FILES_ENTRY] == ["feasibility.csv", "fit.json", "points/*.csv"] and "previous" in record
    with pytest.raises(InputError) as exc:
        OutputFolder(out, force=True)
    assert "notes.txt" in exc.value.message and "points/mine.txt" in exc.value.message
    assert (out / "notes.txt").exists() and (out / "points" / "mine.txt").exists()
    (out / "notes.txt").unlink()
    (out / "points" / "mine.txt").unlink()
    with OutputFolder(out, force=True) as folder:
        folder.open_in_place()
    assert sorted(p.name for p in out.iterdir()) == [RUN_RECORD]


def test_keep_refuses_a_folder_no_run_wrote(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "precious.txt").write_text("notes")
    with pytest.raises(InputError, match="no run.json"):
        OutputFolder(out, keep=True)
    assert [p.name for p in out.iterdir()] == ["precious.txt"]

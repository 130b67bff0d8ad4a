"""``ctrack session ...``: the spellings other tools script against, and one-line errors."""

from __future__ import annotations

import shutil
import tarfile
from pathlib import Path

import pytest

from app.cli import main
from sessions.store import RunStatus, Store
from tests.fixtures_readers import otb_copy
from tracker.types import FrameRecord


@pytest.fixture()
def seq(tmp_path: Path) -> Path:
    return otb_copy(tmp_path / "data", "Couple", n_images=15)


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.slow
def test_new_list_show_export_import(tmp_path: Path, seq: Path, capsys: pytest.CaptureFixture[str]) -> None:
    home = tmp_path / "home"
    code, out, err = _run(capsys, "session", "new", "couple", "--sequence", str(seq), "--home", str(home), "--with-gt")
    assert code == 0 and "created session couple" in out and "15 frames" in out and "15 labelled" in out
    assert f"data directory {home.resolve()}" in err
    # --home before the subcommand works too.
    code, out, _ = _run(capsys, "session", "--home", str(home), "list")
    assert code == 0 and out.splitlines()[1].split()[:5] == ["couple", "unchecked", "15", "15", "0"]
    code, out, _ = _run(capsys, "session", "show", "couple", "--home", str(home))
    assert code == 0 and "check: ok" in out and "15 of 15 frames: 15 box" in out
    gt = tmp_path / "out" / "groundtruth.txt"
    code, out, _ = _run(capsys, "session", "export-gt", "couple", "--format", "vot", "--out", str(gt), "--home", str(home))
    assert code == 0 and gt.is_file() and len(gt.read_text().splitlines()) == 15
    gt.write_text("nan,nan,nan,nan\n" + "".join(line + "\n" for line in gt.read_text().splitlines()[1:]))
    code, out, _ = _run(capsys, "session", "import-gt", "couple", str(gt), "--home", str(home))
    assert code == 0 and "1 frame(s) changed" in out
    with Store(home) as s:
        assert s.get_annotation("couple", 0).absent
        for f in range(6, 15):
            s.clear("couple", f)
    # Labels up to frame 5 of 15: still one line per frame, and the count of unlabelled ones said.
    code, out, err = _run(capsys, "session", "export-gt", "couple", "--format", "vot", "--out", str(gt),
                          "--home", str(home))
    lines = gt.read_text().splitlines()
    assert code == 0 and len(lines) == 15 and lines[6:] == ["nan,nan,nan,nan"] * 9
    assert "wrote 15 line(s), one per frame; 9 of 15 frames unlabelled, written as NaN rows (vot)" in out
    assert "9 of 15 frames unlabelled (first: frame 6)" in err


def test_home_from_environment(tmp_path: Path, seq: Path, capsys: pytest.CaptureFixture[str],
                               monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CTRACK_HOME", str(tmp_path / "envhome"))
    code, _, err = _run(capsys, "session", "new", "x", "--sequence", str(seq))
    assert code == 0 and str(tmp_path / "envhome") in err
    assert (tmp_path / "envhome" / "ctrack.db").is_file()


def test_home_flag_beats_environment_and_default_is_ctrack_data(
        tmp_path: Path, seq: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CTRACK_HOME", str(tmp_path / "envhome"))
    code, _, err = _run(capsys, "session", "new", "x", "--sequence", str(seq), "--home", str(tmp_path / "flag"))
    assert code == 0 and f"data directory {(tmp_path / 'flag').resolve()}" in err
    assert (tmp_path / "flag" / "ctrack.db").is_file() and not (tmp_path / "envhome").exists()
    monkeypatch.delenv("CTRACK_HOME")
    monkeypatch.chdir(tmp_path)
    code, _, err = _run(capsys, "session", "new", "y", "--sequence", str(seq))
    assert code == 0 and f"data directory {(tmp_path / 'ctrack-data').resolve()}" in err
    assert (tmp_path / "ctrack-data" / "ctrack.db").is_file()


@pytest.mark.parametrize("fmt", ["otb", "ptb", "vot", "json"])
def test_export_then_import_with_explicit_format(tmp_path: Path, seq: Path, capsys: pytest.CaptureFixture[str],
                                                 fmt: str) -> None:
    """Every --format spelling of export-gt and import-gt; the file name says nothing about the format."""
    home = tmp_path / "home"
    with Store(home) as s:
        s.create_session("a", seq, import_gt=True)
        s.create_session("b", seq)
        if fmt != "otb":  # OTB has no absent marker
            s.set_absent("a", 3, occluded=True)
    out = tmp_path / "exported" / "boxes.dat"
    code, text, _ = _run(capsys, "session", "export-gt", "a", "--format", fmt, "--out", str(out), "--home", str(home))
    assert code == 0 and str(out) in text and out.is_file()
    code, text, _ = _run(capsys, "session", "import-gt", "b", str(out), "--format", fmt, "--home", str(home))
    assert code == 0 and "15 frame(s) changed" in text
    with Store(home) as s:
        a, b = s.annotations("a"), s.annotations("b")
        assert [(x.frame, x.box) for x in b] == [(x.frame, x.box) for x in a]
        # Flags survive where the format has them (VOT's tag files, JSON).
        assert b[3].occluded is (fmt in ("vot", "json"))


def test_runs_table(tmp_path: Path, seq: Path, capsys: pytest.CaptureFixture[str]) -> None:
    home = tmp_path / "home"
    with Store(home) as s:
        s.create_session("c", seq, import_gt=True)
        gt = s.ground_truth("c")
        run = s.start_run("c", "ct", {"a": 1}, start_frame=0, init_box=gt[0].box_xywh, seed=7)
        s.append_frames(run.id, [FrameRecord(i, g.box_xywh, 1.0, 2.0) for i, g in enumerate(gt)])
        s.finish_run(run.id, RunStatus.FINISHED)
    code, out, _ = _run(capsys, "session", "runs", "c", "--home", str(home))
    row = out.splitlines()[1].split()
    assert code == 0 and row[:8] == [str(run.id), "ct", "finished", "7", "0", "15", "100.0", "0.952"]


def test_show_reports_a_vanished_folder(tmp_path: Path, seq: Path, capsys: pytest.CaptureFixture[str]) -> None:
    home = tmp_path / "home"
    _run(capsys, "session", "new", "c", "--sequence", str(seq), "--home", str(home))
    shutil.rmtree(seq)
    code, out, _ = _run(capsys, "session", "show", "c", "--home", str(home))
    assert code == 1 and "check: missing" in out and "sequence folder is missing" in out
    code, out, _ = _run(capsys, "session", "list", "--home", str(home))
    assert code == 0 and out.splitlines()[1].split()[1] == "missing"


@pytest.mark.parametrize("case", ["unknown-session", "no-folder", "garbage-gt", "otb-absent", "not-a-db", "bad-name",
                                  "out-is-folder", "out-under-file", "import-folder"])
def test_errors_are_one_line_without_traceback(tmp_path: Path, seq: Path, capsys: pytest.CaptureFixture[str],
                                               case: str) -> None:
    home = tmp_path / "home"
    with Store(home) as s:
        s.create_session("c", seq)
        s.set_absent("c", 0)
        s.set_box("c", 1, (1, 1, 5, 5))
    bad = tmp_path / "groundtruth.txt"
    bad.write_text("1,1,5,5\n1,1,five,5\n")
    (tmp_path / "outdir").mkdir()
    (tmp_path / "afile").write_text("")
    argv, expect = {
        "unknown-session": (["show", "nope"], "no session named 'nope' (known: c)"),
        "no-folder": (["new", "d", "--sequence", str(tmp_path / "gone")], "does not exist"),
        "garbage-gt": (["import-gt", "c", str(bad)], "groundtruth.txt:line 2: non-numeric field 'five'"),
        "otb-absent": (["export-gt", "c", "--format", "otb", "--out", str(tmp_path / "o.txt")], "OTB cannot hold frame 0"),
        "not-a-db": (["list"], "not a ctrack session database"),
        "bad-name": (["new", "a b", "--sequence", str(seq)], "session name 'a b'"),
        "out-is-folder": (["export-gt", "c", "--format", "ptb", "--out", str(tmp_path / "outdir")],
                          "outdir: is a folder"),
        "out-under-file": (["export-gt", "c", "--format", "ptb", "--out", str(tmp_path / "afile" / "gt.txt")],
                           "gt.txt: cannot write the GT file"),
        "import-folder": (["import-gt", "c", str(tmp_path / "outdir"), "--format", "json"],
                          "outdir: is a folder, not a file (expected a GT file)"),
    }[case]
    if case == "not-a-db":
        home = tmp_path / "other"
        home.mkdir()
        (home / "ctrack.db").write_text("hello")
    code, _, err = _run(capsys, "session", *argv, "--home", str(home))
    lines = err.strip().splitlines()
    assert code == 2 and "Traceback" not in err
    assert len(lines) == 2 and lines[0].startswith("ctrack: data directory") and expect in lines[1]
    assert lines[1].startswith("ctrack session: error: ")
    # The failed command changed nothing and wrote nothing beside its target.
    with Store(tmp_path / "home") as s:
        assert s.revision("c") == 2 and [x.name for x in s.list_sessions()] == ["c"]
    assert [p.name for p in tmp_path.rglob(".*.tmp")] == []


def test_new_from_an_archive_keeps_a_copy(tmp_path: Path, seq: Path, capsys: pytest.CaptureFixture[str]) -> None:
    home = tmp_path / "home"
    # An image that is a symlink to a file outside the folder: an upload must hold real files, and an
    # archive whose members link outside itself is refused.
    first = seq / "img" / "0001.jpg"
    outside = tmp_path / "outside.jpg"
    shutil.copyfile(first, outside)
    first.unlink()
    first.symlink_to(outside)
    linked = tmp_path / "linked.tar.gz"
    with tarfile.open(linked, "w:gz") as t:
        t.add(seq, arcname=seq.name)
    code, _, err = _run(capsys, "session", "new", "bad", "--sequence", str(linked), "--home", str(home))
    assert code == 2 and "is a link (not allowed" in err
    archive = tmp_path / "up.tar.gz"
    with tarfile.open(archive, "w:gz", dereference=True) as t:
        t.add(seq, arcname=seq.name)
    code, out, _ = _run(capsys, "session", "new", "up", "--sequence", str(archive), "--home", str(home), "--with-gt")
    assert code == 0 and "[imported]" in out and "15 labelled" in out
    assert not any(p.name.startswith(".") for p in (home / "imports").iterdir())  # the refused one left nothing
    code, out, _ = _run(capsys, "session", "new", "cp", "--sequence", str(seq), "--copy", "--home", str(home))
    assert code == 0 and "[imported]" in out
    shutil.rmtree(seq)
    code, out, _ = _run(capsys, "session", "show", "cp", "--home", str(home))
    assert code == 0 and "check: ok" in out and str(home / "imports") in out


def test_runs_table_marks_orphaned_runs(tmp_path: Path, seq: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import socket
    import sqlite3

    home = tmp_path / "home"
    with Store(home) as s:
        s.create_session("c", seq)
        dead = s.start_run("c", "ct", {}, start_frame=0, init_box=(1, 1, 5, 5))
        live = s.start_run("c", "ct", {}, start_frame=0, init_box=(1, 1, 5, 5))
    conn = sqlite3.connect(home / "ctrack.db")
    # A pid above the kernel's maximum (2**22) cannot belong to a live process.
    conn.execute("UPDATE runs SET owner = ? WHERE id = ?", (f"{socket.gethostname()}:{2**22 + 5}", dead.id))
    conn.commit()
    conn.close()
    code, out, _ = _run(capsys, "session", "runs", "c", "--home", str(home))
    status = {int(line.split()[0]): line.split()[2] for line in out.splitlines()[1:]}
    assert code == 0 and status == {dead.id: "orphaned", live.id: "running"}

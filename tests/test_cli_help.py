"""Issue #15 §4 (first use): what ``--help`` and the session commands say to someone new.

serve, synth and table are left to the tests of their own help (issue #15's other parts).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from app.cli import build_parser, main
from app.commands.bench import render
from sessions.store import Store
from tests.test_bad_inputs import _otb

CHECKED = ("track", "eval", "bench", "session", "export-rrd")


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:  # noqa: SLF001 - argparse has no public walk of its subcommands
        if isinstance(action, argparse._SubParsersAction):  # noqa: SLF001
            return dict(action.choices)
    return {}


def _all_checked() -> list[tuple[str, argparse.ArgumentParser]]:
    top = _subparsers(build_parser())
    out = []
    for name in CHECKED:
        out.append((name, top[name]))
        out.extend((f"{name} {sub}", p) for sub, p in _subparsers(top[name]).items())
    return out


@pytest.mark.parametrize(("name", "parser"), _all_checked(), ids=lambda v: v if isinstance(v, str) else "")
def test_every_command_has_a_description_and_every_option_help(name: str, parser: argparse.ArgumentParser) -> None:
    text = parser.format_help()
    assert parser.description, f"ctrack {name} --help has no description line"
    assert "``" not in text and ":mod:" not in text, f"ctrack {name} --help shows reST markup"
    assert "SUB_HOME" not in text
    for action in parser._actions:  # noqa: SLF001
        if action.option_strings and action.help is None:
            pytest.fail(f"ctrack {name}: {'/'.join(action.option_strings)} has no help")


def test_session_commands_show_home_as_a_folder(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["session", "list", "--help"])
    assert "--home DIR" in capsys.readouterr().out


def test_bench_says_one_run_as_one_run() -> None:
    result = {"sequence": "s", "image_wh": [640, 480], "frames": 10, "runs": 1, "cv2_threads": 1, "cpus": [0],
              "presets": {"mil": "default"}, "params_files": {}, "rows": [
                  {"tracker": "mil", "setting": "", "fps_excl": 50.0, "fps_incl": 40.0, "cpu_fps_excl": 55.0,
                   "ratio_to_mil": 1.0}]}
    assert "median of 1 runs" not in render(result) and "one run" in render(result)
    assert "median of 5 runs" in render({**result, "runs": 5})


@pytest.fixture()
def session_home(tmp_path: Path) -> Path:
    home = tmp_path / "home"
    with Store(home) as store:
        store.create_session("s", _otb(tmp_path / "seq"), import_gt=True)
    return home


def test_vot_export_to_a_folder_puts_the_tags_beside_the_gt(
        tmp_path: Path, session_home: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    for out in ("newdir/", "plain", str(tmp_path / "abs" / "groundtruth.txt")):
        assert main(["session", "export-gt", "s", "--format", "vot", "--out", out, "--home", str(session_home)]) == 0
    expected = {"groundtruth.txt", "occlusion.tag", "out-of-frame.tag"}
    assert {p.name for p in (work / "newdir").iterdir()} == expected
    assert {p.name for p in (work / "plain").iterdir()} == expected
    assert {p.name for p in (tmp_path / "abs").iterdir()} == expected
    assert sorted(p.name for p in work.iterdir()) == ["newdir", "plain"]  # nothing dropped in the current folder
    assert main(["session", "export-gt", "s", "--format", "ptb", "--out", "newdir/", "--home", str(session_home)]) == 2
    assert "newdir/: is a folder" in capsys.readouterr().err


def test_import_says_how_a_user_undoes_it_and_list_explains_unchecked(
        tmp_path: Path, session_home: Path, capsys: pytest.CaptureFixture[str]) -> None:
    gt = tmp_path / "groundtruth_rect.txt"
    gt.write_text("".join(f"{50 + i},30,30,30\n" for i in range(6)))
    assert main(["session", "import-gt", "s", str(gt), "--home", str(session_home)]) == 0
    out = capsys.readouterr().out
    assert "Store.undo" not in out and "ctrack session undo s" in out
    assert main(["session", "list", "--home", str(session_home)]) == 0
    cap = capsys.readouterr()
    assert cap.out.splitlines()[1].split()[:2] == ["s", "unchecked"]
    assert "unchecked = the folder is there, its frames not compared" in cap.err and "session show NAME" in cap.err

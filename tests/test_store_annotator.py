"""The one editing API (sessions.annotator): the same edits from the CLI and the web tool, interpolation
decided inside the edit's transaction, exact writes kept apart."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from app.cli import main
from sessions.annotator import Annotator
from sessions.store import Origin, Store
from tests.fixtures_readers import otb_copy
from tracker.types import BoxXYWH


@pytest.fixture()
def home(tmp_path: Path) -> Path:
    seq = otb_copy(tmp_path / "data", "Couple", n_images=12)
    with Store(tmp_path / "home") as s:
        s.create_session("cli", seq)
        s.create_session("web", seq)
    return tmp_path / "home"


def _labels(store: Store, name: str) -> list[tuple[int, BoxXYWH | None, Origin, bool, bool, bool]]:
    return [(a.frame, a.box, a.origin, a.keyframe, a.occluded, a.out_of_view) for a in store.annotations(name)]


@pytest.mark.slow
def test_the_cli_and_the_web_tool_edit_with_the_same_semantics(home: Path, capsys: pytest.CaptureFixture[str]) -> None:
    steps = [("--box", "10,10,20,20", 2), ("--box", "50,30,20,40", 6), ("--occluded", None, 4), ("--absent", None, 9),
             ("--box", "5,5,10,10", 11), ("--delete", None, 9), ("--keyframe", None, 8)]
    for flag, value, frame in steps:
        argv = ["session", "edit", "cli", str(frame), flag, *([value] if value else []), "--home", str(home)]
        assert main(argv) == 0
    assert main(["session", "undo", "cli", "--home", str(home)]) == 0
    out = capsys.readouterr().out
    assert "box on frame 6, 4 frame(s)" in out  # the keyframe and frames 3-5 interpolated: one edit
    with Store(home) as s:
        web = s.annotator("web")  # what the web tool's panels call (ctx.gt)
        web.set_box(2, BoxXYWH(10, 10, 20, 20), "tab")
        web.set_box(6, BoxXYWH(50, 30, 20, 40), "tab")
        web.set_occluded(4, True, "tab")
        web.set_absent(9, "tab")
        web.set_box(11, BoxXYWH(5, 5, 10, 10), "tab")
        web.delete(9, "tab")
        web.make_keyframe(8, "tab")
        web.undo("tab")
        cli = _labels(s, "cli")
        assert cli == _labels(s, "web")
        by_frame = {f: (box, origin, key) for f, box, origin, key, *_ in cli}
        assert by_frame[3][1] is Origin.INTERPOLATED and by_frame[4][1:] == (Origin.DRAWN, True)
        # Deleting the absent keyframe at 9 let 6..11 interpolate again; the keyframe at 8 was undone.
        assert [by_frame[f][1] for f in (7, 8, 9, 10)] == [Origin.INTERPOLATED] * 4


def test_interpolation_is_decided_from_the_committed_labels_not_a_stale_copy(home: Path,
                                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    with Store(home) as s, Store(home) as other:
        tab = s.annotator("web")
        tab.set_box(0, BoxXYWH(0, 0, 10, 10), "tab")
        assert tab.get(8) is None
        real = s.annotate

        def someone_else_edits_first(*args, **kwargs):  # another process's edit lands just before this one
            other.annotator("web").set_box(8, BoxXYWH(80, 0, 10, 10), "other")
            monkeypatch.setattr(s, "annotate", real)
            return real(*args, **kwargs)

        monkeypatch.setattr(s, "annotate", someone_else_edits_first)
        tab.set_box(4, BoxXYWH(40, 40, 10, 10), "tab")
        ann = {a.frame: a for a in s.annotations("web")}
        # Both spans follow the new keyframe, 4..8 too: the edit saw the other process's keyframe at 8
        # (planned from the tab's copy, 5..7 kept the 0..8 interpolation: y = 0 instead of 20).
        assert [ann[f].origin for f in (1, 2, 3, 5, 6, 7)] == [Origin.INTERPOLATED] * 6
        assert ann[2].box == BoxXYWH(20, 20, 10, 10) and ann[6].box == BoxXYWH(60, 20, 10, 10)
        assert tab.get(6) == ann[6]  # and this tab's copy followed


def test_exact_writes_set_only_the_frames_given(home: Path) -> None:
    with Store(home) as s:
        s.set_box("cli", 0, (0, 0, 10, 10))
        s.set_box("cli", 6, (60, 0, 10, 10))
        assert [a.frame for a in s.annotations("cli")] == [0, 6]  # the importers' and scripts' write
        s.annotator("cli").set_box(3, BoxXYWH(30, 0, 10, 10), "a")
        assert [a.frame for a in s.annotations("cli")] == list(range(7))


@pytest.mark.parametrize(
    "edit, match",
    [
        pytest.param(lambda ann: ann.set_occluded(3, True, "a"), "frame 3 has no box to flag occluded",
                     id="occluded-without-box"),
        pytest.param(lambda ann: ann.make_keyframe(5, "a"), "frame 5 is unlabelled", id="keyframe-of-unlabelled"),
        pytest.param(lambda ann: ann.set_box(12, BoxXYWH(1, 1, 5, 5), "a"), "frame 12 outside 0..11",
                     id="frame-out-of-range"),
    ],
)
def test_a_refused_edit_writes_nothing(home: Path, edit: Callable[[Annotator], object], match: str) -> None:
    with Store(home) as s:
        ann = s.annotator("web")
        ann.set_absent(3, "a")
        rev = ann.revision
        with pytest.raises(ValueError, match=match):
            edit(ann)
        assert s.revision("web") == rev and ann.revision == rev


def test_a_refused_cli_edit_says_why(home: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["session", "edit", "web", "7", "--delete", "--home", str(home)]) == 2
    assert capsys.readouterr().err.strip().endswith("frame 7 has no annotation to delete")

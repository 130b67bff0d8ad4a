"""Session creation and export as the web tool does them: data roots, uploaded zips, synthetic, export."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np
import pytest

from app.web import sessions_ui
from app.web.context import AppContext, ServeConfig
from sessions.archive import ArchiveError
from sessions.errors import DatasetError
from sessions.frames import Frame, GroundTruth
from sessions.readers import write_sequence
from sessions.store import Store
from tracker.types import BoxXYWH


def _write(folder: Path, n: int = 6) -> Path:
    frames = (
        Frame(i, np.full((32, 40, 3), 10 * i, np.uint8), np.full((32, 40), 1.5, np.float32), i / 30, GroundTruth.box(4 + i, 5, 10, 8))
        for i in range(n)
    )
    return write_sequence(folder, folder.name, 30.0, frames, colour_ext=".png")


@pytest.fixture()
def ctx(tmp_path):
    root = tmp_path / "data"
    _write(root / "bench" / "seqA")
    _write(root / "seqB")
    (root / "notaseq").mkdir()
    # Recognised as PTB (its GT and frames.json) but without the rgb/ folder: cannot be opened, not offered.
    ann_only = root / "ptb_annotations_only" / "bear"
    ann_only.mkdir(parents=True)
    (ann_only / "bear.txt").write_text("1,1,5,5,1\n")
    (ann_only / "frames.json").write_text('{"imageTimestamp": [0], "depthTimestamp": [0], "imageFrameID": [1], '
                                          '"depthFrameID": [1]}')
    _write(tmp_path / "outside" / "seqC")
    store = Store(tmp_path / "home")
    c = AppContext(ServeConfig(home=tmp_path / "home", data_roots=(root.resolve(),)), store)
    yield c
    c.close()
    store.close()


def test_dataset_folders_listed_only_under_roots(ctx, tmp_path):
    assert sessions_ui.dataset_folders(ctx) == ("data/seqB", "data/bench/seqA")
    assert sessions_ui.resolve_dataset(ctx, "data/bench/seqA") == (tmp_path / "data" / "bench" / "seqA").resolve()
    for bad in ("data/../outside/seqC", str(tmp_path / "outside" / "seqC"), "data/nope", "other/seqB"):
        with pytest.raises(ValueError, match="not a dataset folder under the server's data roots"):
            sessions_ui.resolve_dataset(ctx, bad)


def test_create_from_folder_imports_gt_and_names_uniquely(ctx):
    a = sessions_ui.create_from_folder(ctx, "", "data/seqB", "tab-1")
    b = sessions_ui.create_from_folder(ctx, "", "data/seqB", "tab-1")
    assert (a, b) == ("seqB", "seqB-2")
    assert ctx.store.get_annotation(a, 3).box == BoxXYWH(7, 5, 10, 8)
    ctx.open_session(b)
    assert ctx.n_frames == 6 and ctx.session_name == "seqB-2"
    with pytest.raises(ValueError, match="session name"):
        sessions_ui.create_from_folder(ctx, "bad name!", "data/seqB", "tab-1")


def _staged(ctx, name: str, data: bytes) -> Path:
    """Where DiskUpload leaves a received upload: a private folder in the data directory."""
    folder = ctx.store.home / f".upload-{name}"
    folder.mkdir(parents=True)
    (folder / name).write_bytes(data)
    return folder / name


def test_create_from_zip_and_corrupt_zip(ctx, tmp_path):
    seq = _write(tmp_path / "zipsrc" / "walk")
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for p in seq.rglob("*"):
            if p.is_file():
                zf.write(p, Path("walk") / p.relative_to(seq))
    name = sessions_ui.create_from_zip(ctx, "", "walk.zip", _staged(ctx, "walk.zip", buf.getvalue()), "tab-1")
    assert name == "walk"
    info = ctx.store.get_session(name)
    assert Path(info.sequence_path).is_relative_to(ctx.store.home)  # the store keeps its own copy
    assert ctx.store.get_annotation(name, 0).box == BoxXYWH(4, 5, 10, 8)
    # Unpacked once, straight into the import area: no staging copy of the frames anywhere else.
    copies = [p for p in ctx.store.home.rglob("000000.png") if "colour" in p.parts]
    assert copies == [Path(info.sequence_path) / "colour" / "000000.png"]
    with pytest.raises(ArchiveError, match="^bad.zip: not a readable zip"):
        sessions_ui.create_from_zip(ctx, "x", "bad.zip", _staged(ctx, "bad.zip", b"PK\x03\x04garbage"), "tab-1")
    assert "x" not in sessions_ui.session_names(ctx)


def test_upload_errors_never_name_the_servers_folders(ctx, tmp_path):
    """A nested archive, or one whose content is no sequence: the message names paths inside the upload."""
    for filename, members, expected in [
        ("nested.zip", {"seq/inner.zip": b"PK\x05\x06" + bytes(18)},
         "^nested.zip: member 'seq/inner.zip' is itself an archive"),
        ("notes.zip", {"notes/readme.txt": b"hello"}, "^notes.zip/notes: unrecognised sequence layout"),
    ]:
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as zf:
            for member, data in members.items():
                zf.writestr(member, data)
        with pytest.raises(DatasetError, match=expected) as err:
            sessions_ui.create_from_zip(ctx, "", filename, _staged(ctx, filename, buf.getvalue()), "tab-1")
        assert str(ctx.store.home) not in str(err.value) and "imports" not in str(err.value)
    assert sessions_ui.session_names(ctx) == ()


def test_symlinks_leading_outside_the_data_root_are_not_listed(ctx, tmp_path):
    root = tmp_path / "data"
    (root / "elsewhere").symlink_to(tmp_path / "outside" / "seqC")
    (root / "inside").symlink_to(root / "seqB")
    listed = sessions_ui.dataset_folders(ctx)
    assert "data/elsewhere" not in listed and "data/inside" in listed


@pytest.mark.parametrize("fmt", sessions_ui.EXPORT_FORMATS)
def test_export_writes_file_and_returns_its_bytes(ctx, fmt):
    name = sessions_ui.create_from_folder(ctx, "exp", "data/seqB", "tab-1")
    ctx.open_session(name)
    done = sessions_ui.export_gt(ctx, fmt)
    assert done.filename.startswith("exp-") and done.data and done.notes == ()
    if fmt == "vot":  # a folder of its own (GT + flag tags), downloaded as one zip
        assert done.path == ctx.store.home / "exports" / "exp-vot" and done.filename == "exp-vot.zip"
        with zipfile.ZipFile(io.BytesIO(done.data)) as zf:
            members = ("groundtruth.txt", "occlusion.tag", "out-of-frame.tag")
            assert sorted(zf.namelist()) == [f"exp-vot/{n}" for n in members]
            assert zf.read("exp-vot/groundtruth.txt") == (done.path / "groundtruth.txt").read_bytes()
    else:
        assert done.path.read_bytes() == done.data
    if fmt == "otb":
        first = done.data.decode().splitlines()[0]
        assert [float(v) for v in first.replace("\t", ",").split(",")] == [5, 6, 10, 8]  # 1-based
    with pytest.raises(ValueError, match="unknown export format"):
        sessions_ui.export_gt(ctx, "csv")
    ctx.store.set_absent(name, 2, author="t")
    ctx.store.set_flags(name, 3, occluded=True, author="t")
    if fmt == "otb":  # the format cannot say "absent": a clear error for the notification, no file
        with pytest.raises(ValueError, match="OTB cannot hold frame 2"):
            sessions_ui.export_gt(ctx, fmt)
        return
    again = sessions_ui.export_gt(ctx, fmt)
    assert again.data != done.data
    # What the format cannot hold is reported (PTB has no occlusion flag), not silently dropped.
    assert any("flags of 1 frame(s) not written" in n for n in again.notes) == (fmt == "ptb")
    if fmt == "vot":
        with zipfile.ZipFile(io.BytesIO(again.data)) as zf:
            assert zf.read("exp-vot/occlusion.tag").decode().split() == ["0", "0", "0", "1", "0", "0"]


@pytest.mark.slow
def test_create_synthetic_and_demo(ctx):
    name = sessions_ui.create_synthetic(ctx, "", "glove1", 3, 30, "tab-1")
    assert name == "glove1-3"
    seq = ctx.store.open_sequence(name)
    assert len(seq) == 30 and seq.has_depth
    assert len(ctx.store.annotations(name)) > 0  # the generator's exact GT was imported
    # A second one with the same scenario/seed/frames reuses the rendered folder.
    again = sessions_ui.create_synthetic(ctx, "", "glove1", 3, 30, "tab-1")
    assert again == "glove1-3-2"
    assert ctx.store.get_session(again).sequence_path == ctx.store.get_session(name).sequence_path


def test_serve_start_up_errors_are_one_line(tmp_path, capsys):
    from app.cli import main

    assert main(["serve", "--home", str(tmp_path / "h"), "--session", "nope", "--port", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("ctrack serve: error:") and "nope" in err and "\n" not in err
    assert main(["serve", "--home", str(tmp_path / "h"), "--sequence", str(tmp_path / "missing"), "--port", "0"]) == 2
    assert "missing: not a folder" in capsys.readouterr().err
    assert main(["serve", "--home", str(tmp_path / "h"), "--data-root", str(tmp_path / "nodir"), "--port", "0"]) == 2
    assert "--data-root" in capsys.readouterr().err

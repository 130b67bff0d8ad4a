"""ctrack's own layout: writer/reader round trip, determinism, atomicity and malformed files."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from sessions.errors import DatasetError
from sessions.frames import ABSENT, UNLABELLED, Frame, GroundTruth, GTState
from sessions.readers import CtrackSequence, FrameFlags, detect_format, open_sequence, write_sequence

W, H, N = 64, 48, 6


def make_frames(seed: int = 0, n: int = N, depth: bool = True) -> Iterator[Frame]:
    rng = np.random.default_rng(seed)
    for i in range(n):
        colour = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
        # Whole millimetres plus some zeros (no reading), so the mm round trip is exact.
        depth_m = (rng.integers(0, 4500, (H, W)) / 1000.0).astype(np.float32) if depth else None
        gt = GroundTruth.box(1.5 + i, 2.25, 10.0, 12.5) if i % 3 == 0 else (ABSENT if i % 3 == 1 else UNLABELLED)
        yield Frame(i, colour, depth_m, i / 25.0, gt)


def make_flags(n: int = N) -> list[FrameFlags]:
    return [FrameFlags(occluded=None if i == 0 else i / 10.0, out_of_view=i == 4) for i in range(n)]


def folder_digest(path: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(path.rglob("*")):
        if f.is_file():
            h.update(str(f.relative_to(path)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def test_round_trip_png_is_exact(tmp_path: Path) -> None:
    out = write_sequence(tmp_path / "s", "demo", 25.0, make_frames(), make_flags(), {"generator": "test", "seed": 0},
                         colour_ext=".png")
    seq = open_sequence(out)
    assert isinstance(seq, CtrackSequence)
    assert detect_format(out) == "ctrack"
    assert (len(seq), seq.name, seq.fps, seq.has_depth, seq.image_size) == (N, "demo", 25.0, True, (W, H))
    assert seq.source == {"generator": "test", "seed": 0}
    assert seq.flags == make_flags()
    for written, read in zip(make_frames(), seq, strict=True):
        assert read.index == written.index
        assert read.timestamp_s == written.timestamp_s
        assert read.gt == written.gt
        np.testing.assert_array_equal(read.colour_bgr, written.colour_bgr)
        assert read.depth_m is not None and read.depth_m.dtype == np.float32
        np.testing.assert_allclose(read.depth_m, written.depth_m, atol=1e-6)
    assert [g.state for g in seq.ground_truth[:3]] == [GTState.BOX, GTState.ABSENT, GTState.UNLABELLED]
    assert seq.first_box() == (0, GroundTruth.box(1.5, 2.25, 10.0, 12.5).box_xywh)


def test_jpeg_default_is_close_and_without_depth(tmp_path: Path) -> None:
    # Smooth content: JPEG at quality 95 should stay within a few grey levels on average.
    ramp = np.tile(np.linspace(0, 255, W, dtype=np.uint8)[None, :, None], (H, 1, 3))
    frames = [Frame(i, ramp, None, i / 30.0, UNLABELLED) for i in range(3)]
    out = write_sequence(tmp_path / "s", "ramp", 30.0, iter(frames))
    assert sorted(p.name for p in (out / "colour").iterdir()) == ["000000.jpg", "000001.jpg", "000002.jpg"]
    assert not (out / "depth").exists()
    seq = CtrackSequence(out)
    assert not seq.has_depth and seq.load_depth(0) is None
    assert np.abs(seq.load_colour(1).astype(int) - ramp).mean() < 2.0
    assert seq.flags == [FrameFlags()] * 3


def test_writing_is_deterministic(tmp_path: Path) -> None:
    a = write_sequence(tmp_path / "a", "d", 25.0, make_frames(3), make_flags(), {"seed": 3})
    b = write_sequence(tmp_path / "b", "d", 25.0, make_frames(3), make_flags(), {"seed": 3})
    c = write_sequence(tmp_path / "c", "d", 25.0, make_frames(4), make_flags(), {"seed": 3})
    assert folder_digest(a) == folder_digest(b)
    assert folder_digest(a) != folder_digest(c)


def test_writer_streams_and_sequence_json_comes_last(tmp_path: Path) -> None:
    out = tmp_path / "s"
    seen: list[tuple[int, bool, bool]] = []

    def watching() -> Iterator[Frame]:
        for f in make_frames():
            # When frame i is requested, frame i-1 is already on disk and the folder is not yet complete.
            prev = out / "colour" / f"{f.index - 1:06d}.jpg"
            seen.append((f.index, f.index == 0 or prev.exists(), (out / "sequence.json").exists()))
            yield f

    write_sequence(out, "s", 25.0, watching(), None, {})
    assert seen == [(i, True, False) for i in range(N)]
    assert (out / "sequence.json").exists()
    assert not list(out.rglob(".*.tmp"))


def test_half_written_folder_is_reported(tmp_path: Path) -> None:
    out = write_sequence(tmp_path / "s", "s", 25.0, make_frames(), make_flags(), {})
    (out / "sequence.json").unlink()
    with pytest.raises(DatasetError, match=r"sequence\.json.*incomplete"):
        open_sequence(out)


def test_overwrite_requires_flag_and_removes_stale_frames(tmp_path: Path) -> None:
    out = write_sequence(tmp_path / "s", "s", 25.0, make_frames(), make_flags(), {})
    with pytest.raises(FileExistsError):
        write_sequence(out, "s", 25.0, make_frames(n=2), None, {})
    write_sequence(out, "s2", 25.0, make_frames(n=2, depth=False), None, {}, overwrite=True)
    seq = open_sequence(out)
    assert (len(seq), seq.name, seq.has_depth) == (2, "s2", False)
    assert sorted(p.name for p in (out / "colour").iterdir()) == ["000000.jpg", "000001.jpg"]
    assert not (out / "depth").exists()


@pytest.mark.parametrize(
    "frames, flags, match",
    [
        ([], None, "at least one frame"),
        ([Frame(0, np.zeros((H, W, 3), np.uint8), np.full((H, W), np.nan, np.float32), 0.0, UNLABELLED)], None, "NaN"),
        ([Frame(0, np.zeros((H, W, 3), np.uint8), np.zeros((H, W + 1), np.float32), 0.0, UNLABELLED)], None,
         "depth is"),
        ([Frame(0, np.zeros((H, W), np.uint8), None, 0.0, UNLABELLED)], None, "H×W×3"),
        (list(make_frames(n=2)), [FrameFlags()], "ran out at frame 1"),
        (list(make_frames(n=2)), [FrameFlags()] * 3, "more entries"),
    ],
)
def test_writer_rejects_bad_frames(tmp_path: Path, frames: list[Frame], flags: list[FrameFlags] | None,
                                   match: str) -> None:
    with pytest.raises(ValueError, match=match):
        write_sequence(tmp_path / "s", "s", 25.0, iter(frames), flags, {})
    assert not (tmp_path / "s" / "sequence.json").exists()
    assert not list((tmp_path / "s").glob(".*.tmp"))


def test_frame_flags_validate() -> None:
    with pytest.raises(ValueError, match="occluded"):
        FrameFlags(occluded=1.5)


def _edit_csv(out: Path, line: int, new: str) -> None:
    lines = (out / "frames.csv").read_text().splitlines()
    lines[line - 1] = new
    (out / "frames.csv").write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize(
    "line, content, match",
    [
        (1, "frame,t,state,x,y,w,h,occluded,out_of_view", "header"),
        (3, "1,0.04,box,1,2,3", "6 fields"),
        (3, "7,0.04,absent,,,,,,0", "expected 1"),
        (3, "1,abc,absent,,,,,,0", "timestamp_s = 'abc'"),
        (3, "1,0.04,hidden,,,,,,0", "state = 'hidden'"),
        (3, "1,0.04,box,1,2,-3,4,,0", "width -3"),
        (3, "1,0.04,box,1,2,x,4,,0", "w = 'x'"),
        (3, "1,0.04,absent,1,2,3,4,,0", "box fields"),
        (3, "1,0.04,absent,,,,,2,0", "occluded = 2"),
        (3, "1,0.04,absent,,,,,,yes", "out_of_view"),
    ],
)
def test_malformed_frames_csv(tmp_path: Path, line: int, content: str, match: str) -> None:
    out = write_sequence(tmp_path / "s", "s", 25.0, make_frames(), make_flags(), {})
    _edit_csv(out, line, content)
    with pytest.raises(DatasetError, match=match) as err:
        open_sequence(out)
    assert err.value.path == out / "frames.csv" and err.value.line == line


def _set_meta(out: Path, **changes: object) -> None:
    meta = json.loads((out / "sequence.json").read_text())
    (out / "sequence.json").write_text(json.dumps({**meta, **changes}))


@pytest.mark.parametrize(
    "damage, path, match",
    [
        pytest.param(lambda out: _set_meta(out, frames=N + 1), "frames.csv",
                     r"frames\.csv:line 8: 6 frame rows but sequence.json says 7", id="frame-count"),
        pytest.param(lambda out: _set_meta(out, version=2), "sequence.json", "version 2", id="version"),
        pytest.param(lambda out: _set_meta(out, has_depth="yes"), "sequence.json", "has_depth", id="has-depth-type"),
        pytest.param(lambda out: (out / "sequence.json").write_bytes(b'{"format": "ctrack", "name": "\xff"}'),
                     "sequence.json", r"sequence\.json: not UTF-8 text", id="not-utf8"),
        pytest.param(lambda out: (out / "sequence.json").write_text("{\n  \"format\": \"ctrack\",\n  oops\n}\n"),
                     "sequence.json", r"sequence\.json:line 3: invalid JSON", id="invalid-json"),
        pytest.param(lambda out: (out / "depth" / "000003.png").unlink(), "depth/000003.png",
                     r"depth/000003\.png \(frame 3\): missing", id="missing-depth-frame"),
    ],
)
def test_malformed_meta_and_missing_files(tmp_path: Path, damage: Callable[[Path], object], path: str,
                                          match: str) -> None:
    out = write_sequence(tmp_path / "s", "s", 25.0, make_frames(), make_flags(), {})
    damage(out)
    with pytest.raises(DatasetError, match=match) as err:
        open_sequence(out)
    assert err.value.path == out / path


def _half_size_depth_png(path: Path) -> None:
    ok, buf = cv2.imencode(".png", np.zeros((H // 2, W // 2), np.uint16))
    path.write_bytes(buf.tobytes())


@pytest.mark.parametrize(
    "file, damage, frame, match",
    [
        pytest.param("colour/000002.jpg", lambda p: p.write_bytes(p.read_bytes()[:200]), 2,
                     r"000002\.jpg \(frame 2\): truncated JPEG", id="truncated-jpeg"),
        pytest.param("depth/000004.png", _half_size_depth_png, 4,
                     rf"000004\.png \(frame 4\): depth is {W // 2}x{H // 2} but colour is {W}x{H}", id="depth-size"),
    ],
)
def test_broken_images_fail_when_the_frame_loads(tmp_path: Path, file: str, damage: Callable[[Path], object],
                                                 frame: int, match: str) -> None:
    out = write_sequence(tmp_path / "s", "s", 25.0, make_frames(), make_flags(), {})
    damage(out / file)
    seq = open_sequence(out)  # the folder's structure is fine: the damage shows when the frame decodes
    seq.frame(frame - 1)
    with pytest.raises(DatasetError, match=match) as err:
        seq.frame(frame)
    assert err.value.path == out / file and err.value.frame == frame

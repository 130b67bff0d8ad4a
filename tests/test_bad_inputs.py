"""Issue #15 §3: the bad inputs and faults a battery found that did not give a one-line error.

Each row of :data:`CASES` builds a damaged input in a fresh folder, runs what a user runs (the CLI,
in-process or — for the non-root rows — as another user in a subprocess; the web tool's own code for
the web rows) and checks the contract: exit code ≠ 0, one line on stderr naming the file (and frame
or line where there is one), no traceback, and nothing changed (no session, no import, no output
file). Every row failed before its fix.

Everything here is generated; nothing reads ../shared.
"""

from __future__ import annotations

import io
import json
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from app.cli import main
from sessions.frames import Frame, GroundTruth
from sessions.readers import write_sequence
from sessions.store import Store
from tests.aio_thread import run_in_thread
from tests.conftest import REPO

NOBODY = 65534


@dataclass
class Outcome:
    code: int
    err: str
    unchanged: bool = True  # the case's own check that nothing was written or changed


@dataclass(frozen=True)
class Case:
    run: Callable[[Path], Outcome]
    names: tuple[str, ...]  # what the one line must contain (the file, the frame/line, the problem)


# ---- inputs ------------------------------------------------------------------------------------------


def _otb(folder: Path, n: int = 6) -> Path:
    (folder / "img").mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(n):
        img = cv2.resize(rng.integers(0, 255, (12, 16, 3), dtype=np.uint8), (160, 120), interpolation=cv2.INTER_NEAREST)
        cv2.imwrite(str(folder / "img" / f"{i + 1:04d}.jpg"), img)
    (folder / "groundtruth_rect.txt").write_text("".join(f"{40 + i},30,30,30\n" for i in range(n)))
    return folder


def _ptb(folder: Path, **override: object) -> Path:
    """A Princeton folder whose frames.json is all that is read before the damage shows."""
    (folder / "rgb").mkdir(parents=True)
    (folder / "depth").mkdir()
    meta = {"length": 2, "imageTimestamp": [0, 33000], "imageFrameID": [1, 2], "depthTimestamp": [0, 33000],
            "depthFrameID": [1, 2], "K": [[575.8, 0, 320], [0, 575.8, 240], [0, 0, 1]], **override}
    (folder / "frames.json").write_text(json.dumps(meta))
    (folder / f"{folder.name}.txt").write_text("10,10,20,20,1\n10,10,20,20,2\n")
    return folder


def _ctrack(folder: Path) -> Path:
    frames = (Frame(i, np.full((24, 32, 3), 40 * i, np.uint8), None, i / 30, GroundTruth.box(4, 5, 10, 8))
              for i in range(3))
    return write_sequence(folder, folder.name, 30.0, frames, colour_ext=".png")


def _session_home(tmp: Path) -> tuple[Path, Path]:
    """A store with session ``s`` on a 6-frame OTB folder, GT imported."""
    home = tmp / "home"
    seq = _otb(tmp / "seq")
    with Store(home) as store:
        store.create_session("s", seq, import_gt=True)
    return home, seq


def _store_state(home: Path) -> tuple[object, ...]:
    with Store(home) as store:
        return tuple((s.name, s.n_labelled, store.revision(s.name)) for s in store.list_sessions())


def _cli(*argv: str) -> Outcome:
    """The CLI in-process, its stderr captured (without the session commands' 'data directory' line)."""
    err = io.StringIO()
    stdout, stderr = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = io.StringIO(), err
    try:
        code = main(list(argv))
    except SystemExit as exit_:
        code = int(exit_.code or 0)
    finally:
        sys.stdout, sys.stderr = stdout, stderr
    lines = [ln for ln in err.getvalue().splitlines() if not ln.startswith("ctrack: data directory")]
    return Outcome(code, "\n".join(lines))


def _as_nobody(argv: list[str], cwd: Path, home: Path) -> Outcome:
    """``python -m app.cli ARGV`` as a user who owns neither the checkout nor the data's parent folders."""
    if os.geteuid() != 0:
        cmd = [sys.executable, "-m", "app.cli", *argv]
    elif shutil.which("setpriv"):
        cmd = ["setpriv", f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups",
               sys.executable, "-m", "app.cli", *argv]
    else:
        pytest.skip("running as root without setpriv: cannot run the CLI as another user")
    env = {**os.environ, "HOME": str(home), "PYTHONPATH": str(REPO)}
    env.pop("NUMBA_CACHE_DIR", None)
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    lines = [ln for ln in proc.stderr.splitlines() if not ln.startswith("ctrack: data directory")]
    return Outcome(proc.returncode, "\n".join(lines))


@pytest.fixture()
def scratch() -> Path:
    """A folder the non-root user can enter (pytest's tmp_path lives under a root-only folder)."""
    folder = Path(tempfile.mkdtemp(prefix="ctrack-badinput-"))
    folder.chmod(0o755)
    yield folder
    shutil.rmtree(folder, ignore_errors=True)


def _give_to_nobody(path: Path) -> None:
    if os.geteuid() == 0:
        for p in [path, *path.rglob("*")]:
            os.chown(p, NOBODY, NOBODY, follow_symlinks=False)


# ---- the rows -----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def bomb(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """1 MB on disk holding 1 GiB of zeros, as the battery's bomb.zip."""
    path = tmp_path_factory.mktemp("bomb") / "bomb.zip"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf, \
            zf.open("seq/img/zeros.bin", "w", force_zip64=True) as member:
        chunk = bytes(1 << 20)
        for _ in range(1024):
            member.write(chunk)
    return path


def case_zip_bomb_cli(tmp: Path, bomb: Path) -> Outcome:
    home = tmp / "home"
    out = _cli("session", "new", "b", "--sequence", str(bomb), "--home", str(home))
    written = sum(p.stat().st_size for p in (home / "imports").rglob("*") if p.is_file()) if home.exists() else 0
    out.unchanged = written == 0 and _store_state(home) == ()
    return out


def case_ptb_timestamp_400_digits(tmp: Path) -> Outcome:
    return _cli("eval", str(_ptb(tmp / "p", imageTimestamp=[0, 10**400])), str(tmp / "r.txt"))


def case_ptb_k_400_digits(tmp: Path) -> Outcome:
    return _cli("eval", str(_ptb(tmp / "p", K=[[10**400, 0, 320], [0, 575.8, 240], [0, 0, 1]])), str(tmp / "r.txt"))


def _json_gt(tmp: Path, **entry: object) -> Path:
    frame = {"frame": 0, "box": [1, 2, 3, 4], "occluded": False, "out_of_view": False, "origin": "drawn",
             "keyframe": True, "author": "x", "updated_at": 1.0, **entry}
    path = tmp / "gt.json"
    path.write_text(json.dumps({"format": "ctrack-gt", "version": 1, "frames": [frame]}))
    return path


def _import_json(tmp: Path, **entry: object) -> Outcome:
    home, _ = _session_home(tmp)
    before = _store_state(home)
    out = _cli("session", "import-gt", "s", str(_json_gt(tmp, **entry)), "--home", str(home))
    out.unchanged = _store_state(home) == before
    return out


def case_json_gt_box_400_digits(tmp: Path) -> Outcome:
    return _import_json(tmp, box=[10**400, 2, 3, 4])


def case_json_gt_updated_at_400_digits(tmp: Path) -> Outcome:
    return _import_json(tmp, updated_at=10**400)


def case_sequence_json_width_5000_digits(tmp: Path) -> Outcome:
    seq = _ctrack(tmp / "c")
    meta = (seq / "sequence.json").read_text()
    (seq / "sequence.json").write_text(meta.replace('"width": 32', '"width": 1' + "0" * 5000))
    home = tmp / "home"
    out = _cli("session", "new", "c", "--sequence", str(seq), "--home", str(home))
    out.unchanged = _store_state(home) == ()
    return out


def _unreadable(tmp: Path, which: str) -> Outcome:
    seq = _otb(tmp / "seq")
    _give_to_nobody(tmp)
    target = seq / which
    os.chown(target, 0, 0)
    target.chmod(0o700 if target.is_dir() else 0o600)
    out = _as_nobody(["track", str(seq), "--tracker", "static", "--out", str(tmp / "r.txt")], tmp, tmp)
    out.unchanged = not (tmp / "r.txt").exists()
    return out


def case_gt_file_unreadable(tmp: Path) -> Outcome:
    return _unreadable(tmp, "groundtruth_rect.txt")


def case_img_folder_unreadable(tmp: Path) -> Outcome:
    return _unreadable(tmp, "img")


def case_non_root_help(tmp: Path) -> Outcome:
    """Not an error case: a user who cannot write the checkout runs ``track --help`` (it raised)."""
    out = _as_nobody(["track", "--help"], tmp, Path("/nonexistent"))
    # Inverted so the row reads like the others: success is code 0 and no traceback.
    return Outcome(1 if out.code == 0 else 0, "ok" if out.code == 0 else out.err)


def _corrupt_jpeg(seq: Path, frame: int) -> None:
    path = seq / "img" / f"{frame + 1:04d}.jpg"
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 64] = bytes(range(64, 128))  # the markers at both ends intact
    path.write_bytes(bytes(data))


def case_corrupt_jpeg_track(tmp: Path) -> Outcome:
    seq = _otb(tmp / "seq")
    _corrupt_jpeg(seq, 3)
    out = _cli("track", str(seq), "--tracker", "static", "--out", str(tmp / "r.txt"))
    out.unchanged = not (tmp / "r.txt").exists()
    return out


def case_corrupt_jpeg_table(tmp: Path) -> Outcome:
    seq = _otb(tmp / "seq")
    _corrupt_jpeg(seq, 3)
    return _cli("table", str(seq), "--trackers", "static")


def _eval_rows(tmp: Path, rows: str) -> Outcome:
    seq = _otb(tmp / "seq")
    results = tmp / "r.txt"
    results.write_text("41,31,30,30\n" + rows + "".join(f"{41 + i},31,30,30\n" for i in range(2, 6)))
    return _cli("eval", str(seq), str(results))


def case_eval_inf_row(tmp: Path) -> Outcome:
    return _eval_rows(tmp, "inf,inf,10,10\n")


def case_eval_partly_nan_row(tmp: Path) -> Outcome:
    return _eval_rows(tmp, "10,nan,10,10\n")


def case_eval_six_fields(tmp: Path) -> Outcome:
    return _eval_rows(tmp, "10,10,10,10,1,2\n")


def case_gt_path_is_a_folder(tmp: Path) -> Outcome:
    seq = _otb(tmp / "seq")
    (seq / "groundtruth_rect.txt").unlink()
    (seq / "groundtruth_rect.txt").mkdir()
    return _cli("eval", str(seq), str(tmp / "r.txt"))


def case_gt_path_is_a_self_symlink(tmp: Path) -> Outcome:
    seq = _otb(tmp / "seq")
    (seq / "groundtruth_rect.txt").unlink()
    (seq / "groundtruth_rect.txt").symlink_to("groundtruth_rect.txt")
    return _cli("eval", str(seq), str(tmp / "r.txt"))


# ---- web rows: the web tool's own code; a refusal is its error, the "exit code" 2 ----------------------


def _web_ctx(tmp: Path):  # noqa: ANN202 - AppContext, imported late (viser)
    from app.web.context import AppContext, ServeConfig

    root = tmp / "data"
    _ctrack(root / "seqA")
    return AppContext(ServeConfig(home=tmp / "home", data_roots=(root.resolve(),)), Store(tmp / "home"))


def _web_error(fn: Callable[[], object]) -> Outcome:
    from sessions.errors import DatasetError

    try:
        fn()
    except (DatasetError, ValueError) as err:
        return Outcome(2, str(err))
    return Outcome(0, "")


def case_web_nested_archive_path(tmp: Path) -> Outcome:
    from app.web import sessions_ui

    ctx = _web_ctx(tmp)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("seq/inner.zip", b"PK\x05\x06" + bytes(18))
    staged = ctx.store.home / ".upload-t" / "nested.zip"
    staged.parent.mkdir(parents=True)
    staged.write_bytes(buf.getvalue())
    out = _web_error(lambda: sessions_ui.create_from_zip(ctx, "", "nested.zip", staged, "t"))
    out.unchanged = sessions_ui.session_names(ctx) == () and str(ctx.store.home) not in out.err
    ctx.close()
    ctx.store.close()
    return out


def case_web_symlink_outside_root_listed(tmp: Path) -> Outcome:
    from app.web import sessions_ui

    ctx = _web_ctx(tmp)
    _ctrack(tmp / "private" / "secret-seq")
    (tmp / "data" / "secret-seq").symlink_to(tmp / "private" / "secret-seq")
    listed = sessions_ui.dataset_folders(ctx)
    ctx.close()
    ctx.store.close()
    leaked = any("secret" in label for label in listed)
    return Outcome(0 if leaked else 2, "data/secret-seq listed" if leaked else "data/secret-seq: not listed")


def case_web_upload_over_cap(tmp: Path) -> Outcome:
    from tests.test_web_upload import PART, _Harness

    harness = _Harness(tmp, max_bytes=PART)
    try:
        harness.upload("big.zip", b"z" * (4 * PART))
    finally:
        harness.close()
    out = Outcome(2 if harness.refused else 0, "\n".join(harness.refused))
    out.unchanged = harness.received == [] and not any(p.name.startswith(".upload-") for p in tmp.iterdir())
    return out


def case_web_malformed_websocket_message(tmp: Path) -> Outcome:
    """A garbage message on the socket: the server's console gets one line, not a traceback."""
    import asyncio

    import viser
    import websockets

    from app.web import wsguard

    record: list[str] = []

    class Keep(logging.Handler):
        def emit(self, r: logging.LogRecord) -> None:
            record.append(self.format(r))

    handler = Keep()
    handler.setFormatter(logging.Formatter("%(message)s"))  # exc_info, if left on the record, is appended
    logger = logging.getLogger("websockets.server")
    logger.addHandler(handler)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    wsguard.install()

    async def send() -> None:
        url = f"ws://127.0.0.1:{server.get_port()}"
        async with websockets.connect(url, subprotocols=[websockets.Subprotocol(f"viser-v{viser.__version__}")]) as ws:
            await ws.send(b"\x00\x01not msgpack")
            try:
                await asyncio.wait_for(ws.recv(), 30)  # the server closes the connection
                await asyncio.wait_for(ws.recv(), 30)
            except (websockets.exceptions.ConnectionClosed, TimeoutError):
                pass

    try:
        run_in_thread(send)
    finally:
        server.stop()
        logger.removeHandler(handler)
    return Outcome(2, "\n".join(record) or "nothing logged")


CASES: dict[str, Case] = {
    "zip-bomb-cli": Case(case_zip_bomb_cli, ("bomb.zip", "zeros.bin", "zip bomb")),
    "ptb-timestamp-400-digits": Case(case_ptb_timestamp_400_digits, ("frames.json", "imageTimestamp[1]", "frame 1")),
    "ptb-K-400-digits": Case(case_ptb_k_400_digits, ("frames.json", "K = ", "3x3")),
    "json-gt-box-400-digits": Case(case_json_gt_box_400_digits, ("gt.json", "frames[0]", "box")),
    "json-gt-updated-at-400-digits": Case(case_json_gt_updated_at_400_digits, ("gt.json", "frames[0]", "updated_at")),
    "sequence-json-width-5000-digits": Case(case_sequence_json_width_5000_digits, ("sequence.json", "4300 digits")),
    "gt-file-unreadable": Case(case_gt_file_unreadable, ("groundtruth_rect.txt", "Permission denied")),
    "img-folder-unreadable": Case(case_img_folder_unreadable, ("seq/img", "Permission denied")),
    "non-root-track-help": Case(case_non_root_help, ("ok",)),
    "corrupt-jpeg-track": Case(case_corrupt_jpeg_track, ("0004.jpg", "frame 3", "Corrupt JPEG data")),
    "corrupt-jpeg-table": Case(case_corrupt_jpeg_table, ("0004.jpg", "frame 3", "Corrupt JPEG data")),
    "eval-inf-row": Case(case_eval_inf_row, ("r.txt:line 2", "infinite")),
    "eval-partly-nan-row": Case(case_eval_partly_nan_row, ("r.txt:line 2", "partly NaN")),
    "eval-six-fields": Case(case_eval_six_fields, ("r.txt:line 2", "6 fields")),
    "gt-path-is-a-folder": Case(case_gt_path_is_a_folder, ("groundtruth_rect.txt: is a folder",)),
    "gt-path-is-a-self-symlink": Case(case_gt_path_is_a_self_symlink, ("groundtruth_rect.txt: is a symbolic link",)),
    "web-nested-archive-path": Case(case_web_nested_archive_path, ("nested.zip: member 'seq/inner.zip'", "archive")),
    "web-symlink-outside-root": Case(case_web_symlink_outside_root_listed, ("not listed",)),
    "web-upload-over-cap": Case(case_web_upload_over_cap, ("big.zip", "over the upload limit")),
    "web-malformed-websocket-message": Case(case_web_malformed_websocket_message,
                                            ("ctrack serve: closed a connection", "malformed message")),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CASES))
def test_bad_input_gets_one_line_naming_it(name: str, scratch: Path, request: pytest.FixtureRequest) -> None:
    case = CASES[name]
    args = (scratch, request.getfixturevalue("bomb")) if name == "zip-bomb-cli" else (scratch,)
    out = case.run(*args)
    assert out.code != 0, f"{name}: exit code 0 (stderr: {out.err!r})"
    assert "Traceback" not in out.err
    lines = out.err.splitlines()
    assert len(lines) == 1, f"{name}: expected one line, got {lines!r}"
    for part in case.names:
        assert part in lines[0], f"{name}: {part!r} not in {lines[0]!r}"
    assert out.unchanged, f"{name}: something was written or changed"


def test_the_web_tool_shows_a_damaged_frame_with_a_warning(scratch: Path) -> None:
    """Not an error in the viewer: the frame as decoded, and a warning naming the file and frame."""
    from app.web.framecache import DisplayCache
    from sessions.readers import open_sequence

    seq = _otb(scratch / "seq")
    _corrupt_jpeg(seq, 3)
    cache = DisplayCache(open_sequence(seq), workers=1)
    try:
        entry, good = cache.get(3), cache.get(2)
    finally:
        cache.close()
    assert entry.colour_bgr.shape == (120, 160, 3) and good.warning is None
    assert entry.warning is not None and "0004.jpg (frame 3)" in entry.warning and "Corrupt JPEG data" in entry.warning

"""Browser uploads go to disk part by part under a size cap (app.web.zipimport.DiskUpload), over a real websocket.

The client side speaks viser's own upload protocol (FileTransferStartUpload, then FileTransferPart in
512 KiB parts, as viser's UploadButton.tsx sends them), so the server code is exercised as a browser
drives it.
"""

from __future__ import annotations

import asyncio
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import msgspec
import pytest
import viser
import websockets

from app.web.zipimport import DiskUpload, client_facing
from sessions.errors import DatasetError
from tests.aio_thread import run_in_thread

PART = 512 * 1024


class _Harness:
    def __init__(self, folder: Path, max_bytes: int) -> None:
        self.server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        self.ready = threading.Event()
        self.done = threading.Event()
        self.received: list[tuple[str, bytes, Path]] = []
        self.refused: list[str] = []
        self.button_uuid = ""

        @self.server.on_client_connect
        def _(client: viser.ClientHandle) -> None:
            button = client.gui.add_upload_button("Create from zip…")
            self.receiver = DiskUpload(button, folder, max_bytes, self._file, self._refuse)
            self.button_uuid = button._impl.uuid  # noqa: SLF001 - the client needs it, as the browser has it
            self.ready.set()

    def _file(self, name: str, path: Path) -> None:
        self.received.append((name, path.read_bytes(), path))
        self.done.set()

    def _refuse(self, why: str) -> None:
        self.refused.append(why)
        self.done.set()

    def upload(self, filename: str, data: bytes, *, declared: int | None = None,
               order: list[int] | None = None) -> None:
        """Send ``data`` as the browser would (optionally lying about its size, or reordering parts)."""
        url = f"ws://127.0.0.1:{self.server.get_port()}"

        async def go() -> None:
            async with websockets.connect(url, subprotocols=[websockets.Subprotocol(f"viser-v{viser.__version__}")],
                                          max_size=None) as ws:
                drain = asyncio.ensure_future(_drain(ws))
                # viser counts a client as connected at its first camera message (the browser sends one at once).
                await ws.send(_msg("ViewerCameraMessage", wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, 0.0, 1.0), fov=1.0,
                                   near=0.01, far=100.0, image_height=480, image_width=640, look_at=(0.0, 0.0, 0.0),
                                   up_direction=(0.0, 1.0, 0.0)))
                await asyncio.get_running_loop().run_in_executor(None, self.ready.wait, 60)
                parts = [data[i:i + PART] for i in range(0, len(data), PART)]
                transfer = str(uuid.uuid4())
                await ws.send(_msg("FileTransferStartUpload", source_component_uuid=self.button_uuid,
                                   transfer_uuid=transfer, filename=filename, mime_type="application/zip",
                                   part_count=len(parts), size_bytes=len(data) if declared is None else declared))
                for i in order if order is not None else range(len(parts)):
                    await ws.send(_msg("FileTransferPart", source_component_uuid=self.button_uuid,
                                       transfer_uuid=transfer, part_index=i, content=parts[i]))
                await asyncio.get_running_loop().run_in_executor(None, self.done.wait, 60)
                drain.cancel()

        run_in_thread(go, timeout_s=180)

    def close(self) -> None:
        self.server.stop()


async def _drain(ws: Any) -> None:
    while True:
        await ws.recv()


def _msg(kind: str, **fields: Any) -> bytes:
    return msgspec.msgpack.encode({"type": kind, **fields})


@pytest.fixture()
def harness(tmp_path: Path):
    h = _Harness(tmp_path, max_bytes=3 * PART)
    yield h
    h.close()


def _leftovers(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if p.name.startswith(".upload-")]


def test_an_upload_arrives_on_disk_and_is_deleted_after_its_import(harness: _Harness, tmp_path: Path) -> None:
    data = bytes(range(256)) * 5000  # 1.28 MB: three parts, the last one short
    harness.upload("../../my seq.zip", data)
    assert harness.refused == []
    (name, got, path), = harness.received
    assert name == "my seq.zip" and got == data  # the browser's file name cannot pick a path
    assert path.parent.parent == tmp_path
    deadline = time.monotonic() + 30  # deleted once on_file has returned, on viser's worker thread
    while _leftovers(tmp_path) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize(
    ("declared", "size", "order", "why"),
    [
        (None, 4 * PART, None, "over the upload limit"),  # announced too big: refused at once
        (PART, 2 * PART, None, "more bytes than"),  # a client that lies about the size
        (None, 2 * PART, [1, 0], "arrived when 0 was expected"),
    ],
)
def test_uploads_over_the_cap_or_malformed_are_refused_and_deleted(
        harness: _Harness, tmp_path: Path, declared: int | None, size: int, order: list[int] | None, why: str) -> None:
    harness.upload("big.zip", b"z" * size, declared=declared, order=order)
    assert harness.received == []
    assert len(harness.refused) == 1 and harness.refused[0].startswith("big.zip: ") and why in harness.refused[0]
    assert _leftovers(tmp_path) == []


def test_client_facing_errors_name_paths_inside_the_upload(tmp_path: Path) -> None:
    home, upload = tmp_path / "home", tmp_path / "home" / ".upload-x" / "walk.zip"
    inner = home / "imports" / "0123abcd" / "seq" / "walk" / "img" / "0004.jpg"
    shown = client_facing(DatasetError(inner, "corrupt JPEG data", frame=3), home, upload, "walk.zip")
    assert str(shown) == "walk.zip/walk/img/0004.jpg (frame 3): corrupt JPEG data"
    assert str(client_facing(DatasetError(upload, "not a readable archive"), home, upload, "walk.zip")) == \
        "walk.zip: not a readable archive"
    elsewhere = DatasetError(tmp_path / "data" / "x.txt", "bad")
    assert client_facing(elsewhere, home, upload, "walk.zip") is elsewhere

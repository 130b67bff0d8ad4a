"""Uploaded sequence archives: received onto disk part by part under a size cap, and errors shown
with paths inside the archive.

viser keeps every part of an upload in memory and joins them (a 300 MB upload raised the server's
memory by 600 MB) with no size limit. :class:`DiskUpload` takes over one upload button's transfers:
each part is appended to a file under the data directory as it arrives, and a transfer that
announces or sends more than ``max_bytes`` is refused and deleted. The finished file goes to the
store's :meth:`~sessions.store.Store.import_sequence`, which unpacks it once into its import area
with :func:`sessions.archive.extract_archive` (the same routine and limits as ``ctrack session new
--sequence seq.zip``); nothing is copied a second time.

A browser must never see the server's own folders: :func:`client_facing` re-states an error about a
file inside the upload (or inside the store's unpacked copy) as ``upload.zip/seq/img/0001.jpg``.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from viser import _messages as viser_messages

from sessions.errors import DatasetError
from sessions.store.sessions import IMPORTS_DIR
from tracker.params import param, validate


@dataclass(frozen=True)
class UploadLimits:
    """What one browser upload may be."""

    max_upload_mb: float = param(1024.0, unit="MiB", lo=1.0, hi=65536.0,
                                 doc="Largest archive a browser may upload (ctrack serve --max-upload-mb). "
                                     "Larger: bigger sequences, more disk while it is unpacked.")

    def __post_init__(self) -> None:
        validate(self)

    @property
    def max_bytes(self) -> int:
        return int(self.max_upload_mb * 1024 * 1024)


DEFAULT_MAX_UPLOAD_MB: float = UploadLimits().max_upload_mb


class UploadRefused(ValueError):
    """An upload stopped before it completed; the message says why, naming the file as uploaded."""


def shown_name(filename: str) -> str:
    """The uploaded file's own name, as safe to use as a file name (the browser sends it)."""
    name = re.sub(r"[^A-Za-z0-9._ -]+", "_", Path(filename.replace("\\", "/")).name).strip(" .")
    return name or "upload.zip"


@dataclass
class _Transfer:
    uuid: str
    filename: str
    size: int
    parts: int
    folder: Path
    file: IO[bytes]
    next_part: int = 0
    received: int = 0


class DiskUpload:
    """Receive ``button``'s uploads onto disk under ``folder``, at most ``max_bytes`` each.

    ``on_file(filename, path)`` runs on viser's worker threads once a file is complete; the file and its
    temporary folder are deleted when it returns. ``on_refused(message)`` is told why an upload was
    stopped (too big, parts missing or out of order). One transfer at a time: a new one replaces it.
    Other widgets' transfers go to viser as before.
    """

    def __init__(self, button: Any, folder: Path, max_bytes: int, on_file: Callable[[str, Path], None],
                 on_refused: Callable[[str], None]) -> None:
        impl = button._impl  # noqa: SLF001 - viser has no public hook for the transfer messages
        gui = impl.gui_api
        self._uuid: str = impl.uuid
        self._iface = gui._websock_interface  # noqa: SLF001
        self._executor = gui._thread_executor  # noqa: SLF001
        self._folder, self._max_bytes = folder, max_bytes
        self._on_file, self._on_refused = on_file, on_refused
        self._lock = threading.Lock()
        self._current: _Transfer | None = None
        self._viser_handlers: dict[type, Callable[[Any, Any], Any]] = {
            viser_messages.FileTransferStartUpload: gui._handle_file_transfer_start,  # noqa: SLF001
            viser_messages.FileTransferPart: gui._handle_file_transfer_part,  # noqa: SLF001
        }
        for cls, handler in self._viser_handlers.items():
            self._iface.unregister_handler(cls, handler)
            self._iface.register_handler(cls, self._route)

    def close(self) -> None:
        """Stop taking transfers (viser gets them back) and delete a half-received file."""
        for cls, handler in self._viser_handlers.items():
            self._iface.unregister_handler(cls, self._route)
            self._iface.register_handler(cls, handler)
        with self._lock:
            self._drop()

    # -- message handling (viser's event loop) ---------------------------------------------------
    def _route(self, client_id: Any, message: Any) -> None:
        if message.source_component_uuid != self._uuid:
            self._viser_handlers[type(message)](client_id, message)
        elif isinstance(message, viser_messages.FileTransferStartUpload):
            self._start(message)
        else:
            self._part(message)

    def _start(self, m: Any) -> None:
        with self._lock:
            self._drop()
            name = shown_name(m.filename)
            if m.size_bytes > self._max_bytes:
                self._refuse(m.transfer_uuid, m.size_bytes, f"{name}: {_mb(m.size_bytes)} is over the upload limit of "
                                                            f"{_mb(self._max_bytes)} (ctrack serve --max-upload-mb)")
                return
            folder = Path(tempfile.mkdtemp(prefix=".upload-", dir=self._folder))
            self._current = _Transfer(m.transfer_uuid, name, m.size_bytes, m.part_count, folder,
                                      open(folder / name, "wb"))
            if m.part_count == 0:
                self._finish()

    def _part(self, m: Any) -> None:
        with self._lock:
            t = self._current
            if t is None or m.transfer_uuid != t.uuid:
                return  # a refused or replaced transfer: its remaining parts are dropped unread
            if m.part_index != t.next_part:
                self._refuse(t.uuid, t.size, f"{t.filename}: upload part {m.part_index} arrived when "
                                             f"{t.next_part} was expected; upload it again")
                return
            t.received += len(m.content)
            if t.received > t.size or t.received > self._max_bytes:
                self._refuse(t.uuid, t.size, f"{t.filename}: more bytes than the {_mb(min(t.size, self._max_bytes))} "
                                             "announced or allowed; upload refused")
                return
            try:
                t.file.write(m.content)
            except OSError as err:
                self._refuse(t.uuid, t.size, f"{t.filename}: cannot store the upload ({err.strerror or err})")
                return
            t.next_part += 1
            self._ack(t.uuid, t.received, t.size)
            if t.next_part == t.parts:
                self._finish()

    # -- helpers (called with the lock held) -----------------------------------------------------
    def _finish(self) -> None:
        t = self._current
        assert t is not None
        self._current = None
        t.file.close()
        if t.received != t.size:
            shutil.rmtree(t.folder, ignore_errors=True)
            self._tell(f"{t.filename}: {t.received} bytes arrived of the {t.size} announced; upload it again")
            return
        self._ack(t.uuid, t.size, t.size)

        def hand_over() -> None:
            try:
                self._on_file(t.filename, t.folder / t.filename)
            finally:
                shutil.rmtree(t.folder, ignore_errors=True)

        self._executor.submit(hand_over)

    def _refuse(self, transfer: str, size: int, why: str) -> None:
        self._drop()
        # The browser shows progress until every byte is acknowledged: close it, then say why.
        self._ack(transfer, size, size)
        self._tell(why)

    def _drop(self) -> None:
        t, self._current = self._current, None
        if t is not None:
            t.file.close()
            shutil.rmtree(t.folder, ignore_errors=True)

    def _ack(self, transfer: str, done: int, total: int) -> None:
        self._iface.queue_message(viser_messages.FileTransferPartAck(
            source_component_uuid=self._uuid, transfer_uuid=transfer, transferred_bytes=done, total_bytes=total))

    def _tell(self, why: str) -> None:
        self._executor.submit(self._on_refused, why)


def _mb(n: int) -> str:
    return f"{n / 2**20:.0f} MiB" if n >= 2**20 else f"{n} bytes"


def client_facing(err: DatasetError, home: Path, upload: Path, filename: str) -> DatasetError:
    """``err`` with its path re-stated inside the upload when it names the server's copy of it:
    ``upload`` itself becomes ``filename``, a file unpacked under ``home/imports/<id>/seq/`` becomes
    ``filename/<path inside the archive>``; anything else under ``home`` loses the ``home`` part."""
    path = Path(os.path.abspath(err.path))
    home = Path(os.path.abspath(home))
    if path == Path(os.path.abspath(upload)):
        shown = Path(filename)
    elif path.is_relative_to(home / IMPORTS_DIR):
        inside = path.relative_to(home / IMPORTS_DIR).parts[2:]  # <id or staging>/seq/...
        shown = Path(filename, *inside)
    elif path.is_relative_to(home):
        shown = path.relative_to(home)
    else:
        return err
    return type(err)(shown, err.problem, line=err.line, frame=err.frame)


"""One console line, not a traceback, for a browser's malformed websocket message.

viser decodes each incoming message in its connection handler; one that does not decode (not
MessagePack, an unknown message type, wrong fields) raises there, the connection closes, and the
``websockets`` library logs "connection handler failed" with the whole traceback — one per bad
message, from anyone who can reach the port. :func:`install` turns exactly those records into one
line naming the problem; an exception raised anywhere else in a handler keeps its traceback (that
one is a bug of ours, and the trace is what fixes it).
"""

from __future__ import annotations

import logging
from types import TracebackType

# Where viser decodes a client's bytes into a message object (viser/infra/_infra.py, _messages.py).
_DECODING_FRAMES = frozenset({"_message_consumer", "deserialize", "_from_serializable_dict"})
_LOGGER = "websockets.server"


def _raised_while_decoding(tb: TracebackType | None) -> bool:
    while tb is not None:
        if tb.tb_frame.f_code.co_name in _DECODING_FRAMES:
            return True
        tb = tb.tb_next
    return False


class _OneLine(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        if record.exc_info and record.exc_info[1] is not None and _raised_while_decoding(record.exc_info[2]):
            err = record.exc_info[1]
            detail = str(err) or type(err).__name__
            record.msg = "ctrack serve: closed a connection that sent a malformed message (%s: %s)"
            record.args = (type(err).__name__, detail.splitlines()[0][:200])
            record.exc_info = None
            record.exc_text = None
        return True


_FILTER = _OneLine()


def install() -> None:
    """Add the filter to the websockets server logger (idempotent)."""
    logger = logging.getLogger(_LOGGER)
    if _FILTER not in logger.filters:
        logger.addFilter(_FILTER)

"""Live frame sources named by URI, the capture thread that reads them, and recording to disk.

URIs (``open_source``):

* ``openni:[URI]`` — an OpenNI2 device (Kinect v1, Xtion, Orbbec); empty URI: any device.
* ``realsense:[SERIAL]`` — an Intel RealSense camera; empty serial: the first one.
* ``freenect:[INDEX]`` — a Kinect v1 through libfreenect; default index 0.
* ``replay:DIR[@FPS]`` — a recorded sequence played as a camera, at its recorded rate or at FPS.

Each device backend is imported only when its source is opened, from an optional extra
(``pip install 'ctrack[realsense]'``, ``[openni]``, ``[freenect]``). Every source delivers colour and depth
registered to colour in float metres (0 = no reading) and records the colour intrinsics.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from sessions.frames import Sequence
from sessions.sources.base import CameraIntrinsics, CapturedFrame, Source, SourceError
from sessions.sources.capture import Capture, CaptureStats, Subscription
from sessions.sources.record import RecordingSummary, record

SCHEMES = ("openni", "realsense", "freenect", "replay")


def _default_opener(spec: str) -> Sequence:
    from sessions.readers import open_sequence

    return open_sequence(Path(spec))


def parse_replay(rest: str) -> tuple[str, float | None]:
    """``DIR[@FPS]`` → (DIR, FPS or None). A trailing ``@…`` that is not a number belongs to the path."""
    head, sep, tail = rest.rpartition("@")
    if sep:
        try:
            fps = float(tail)
        except ValueError:
            return rest, None
        if not fps > 0 or fps != fps or fps == float("inf"):
            raise SourceError(f"replay:{rest}: frame rate must be a positive number, got {tail!r}")
        return head, fps
    return rest, None


def open_source(uri: str, *, open_sequence: Callable[[str], Sequence] | None = None) -> Source:
    """The (not yet opened) source a URI names; ``open_sequence`` reads ``replay:`` targets (default: a
    dataset folder through :func:`sessions.readers.open_sequence`)."""
    scheme, sep, rest = uri.partition(":")
    if not sep or scheme not in SCHEMES:
        raise SourceError(f"source {uri!r}: expected one of " + ", ".join(f"{s}:" for s in SCHEMES)
                          + " (e.g. realsense:, openni:, freenect:0, replay:DIR@30)")
    if scheme == "replay":
        from sessions.sources.replay import ReplaySource

        if not rest:
            raise SourceError("replay: expected replay:DIR[@FPS]")
        target, fps = parse_replay(rest)
        seq = (open_sequence or _default_opener)(target)
        return ReplaySource(seq, fps, uri=uri)
    if scheme == "realsense":
        from sessions.sources.realsense import RealSenseSource

        return RealSenseSource(rest, uri=uri)
    if scheme == "openni":
        from sessions.sources.openni import OpenNISource

        return OpenNISource(rest, uri=uri)
    from sessions.sources.freenect import FreenectSource

    try:
        index = int(rest) if rest else 0
    except ValueError:
        raise SourceError(f"{uri}: expected freenect:INDEX with an integer index, got {rest!r}") from None
    return FreenectSource(index, uri=uri)


__all__ = [
    "SCHEMES", "CameraIntrinsics", "Capture", "CaptureStats", "CapturedFrame", "RecordingSummary", "Source",
    "SourceError", "Subscription", "open_source", "parse_replay", "record",
]

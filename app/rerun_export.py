"""A tracker run as a rerun recording (.rrd), openable with ``rerun file.rrd`` or the web viewer.

What is logged, on the timeline ``frame`` (sequence index of the dataset):

========================  ====================================================================
entity                    content
========================  ====================================================================
``frame/colour``          the colour frame, JPEG (``cv2.imencode`` of the BGR frame: ~45 KiB a
                          frame at 640×480 instead of 900 KiB raw)
``frame/depth``           colourised depth, JPEG (optional: ``include_depth``)
``frame/colour/gt``       the GT box (an empty batch on absent / unlabelled frames: none drawn)
``frame/colour/tracker``  the tracker's box (empty while it reports the target absent)
``frame/colour/ct``       CT's Kalman-corrected centre (rgbd only)
``frame/colour/vrv``      VR-V's depth-tracker centre (rgbd only; empty without a depth fix)
``feedback/d_cd`` etc.    d_CD, d_D (px) and s_hist as scalars
``feedback/row``          the fired Table 1 row (1–9 paper, 10–18 filled by rule) as a scalar
``feedback/log``          the same as text, with the mode and actions (``rr.TextLog``)
``threshold/*``           the measures' band boundaries (λ0, λ1, ε0, δ0, δ1) of the run, at its first and last
                          frame (flat lines, drawn in the measures' plots by the default layout, :func:`blueprint`)
``metrics/iou``           per-frame IoU against the GT
``run``                   static text: tracker, parameters, metrics
========================  ====================================================================

Everything per frame is sent as columns (``rr.send_columns``), one call per entity (images in
chunks of :data:`IMAGE_CHUNK_FRAMES`), not one ``log`` call per entity and frame.

:func:`log_run` writes this onto any recording stream. :func:`export_run` sends it to a file, and
``ctrack serve --rerun`` (:mod:`app.rerun_live`) sends it to the live viewer's gRPC proxy.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence as Seq
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from sessions.frames import GTState, Sequence
from tracker import params as tparams
from tracker.feedback import MEASURES, FeedbackParams, FeedbackRecord, Measure, Report, RowSource
from tracker.types import BoxXYWH, FrameRecord

APP_ID = "ctrack"
GT_COLOUR = (40, 200, 40)
TRACKER_COLOUR = (230, 40, 40)
CT_COLOUR = (255, 200, 0)
VRV_COLOUR = (0, 160, 255)


@dataclass(frozen=True)
class ExportSummary:
    path: Path
    frames: int
    feedback_frames: int
    bytes: int


# Frames per image chunk: a run goes out as columns (a few calls per entity instead of ~10 ``log``
# calls per frame, which cost ~1.4 s of GIL time per 600 frames); images in chunks of ~1.5 MB
# rather than one chunk of the whole run, so a viewer can show the first frames while the rest arrive.
IMAGE_CHUNK_FRAMES = 32


def _frames(indices: Seq[int]) -> list[Any]:
    return [rr.TimeColumn("frame", sequence=np.asarray(indices, dtype=np.int64))]


def _send_boxes(rec: rr.RecordingStream, entity: str, indices: Seq[int], boxes: Seq[BoxXYWH | None], label: str,
                colour: tuple[int, int, int]) -> None:
    """One box or none per frame: a frame without one gets an empty batch, so nothing is drawn there."""
    xywh = np.array([[b.x, b.y, b.w, b.h] for b in boxes if b is not None], dtype=np.float32).reshape(-1, 4)
    if not len(xywh):
        return
    half = xywh[:, 2:] / 2
    cols = rr.Boxes2D.columns(centers=xywh[:, :2] + half, half_sizes=half, labels=[label] * len(xywh),
                              colors=[colour] * len(xywh))
    rec.send_columns(entity, indexes=_frames(indices), columns=cols.partition([int(b is not None) for b in boxes]))


def _send_points(rec: rr.RecordingStream, entity: str, indices: Seq[int], points: Seq[tuple[float, float] | None],
                 label: str, colour: tuple[int, int, int]) -> None:
    xy = np.array([p for p in points if p is not None], dtype=np.float32).reshape(-1, 2)
    if not len(xy):
        return
    cols = rr.Points2D.columns(positions=xy, labels=[label] * len(xy), colors=[colour] * len(xy), radii=[4.0] * len(xy))
    rec.send_columns(entity, indexes=_frames(indices), columns=cols.partition([int(p is not None) for p in points]))


def _send_scalars(rec: rr.RecordingStream, entity: str, indices: Seq[int], values: Seq[float | None]) -> None:
    """The frames that have a value (None and NaN are left out: the plot has a gap there)."""
    v = np.array([np.nan if x is None else x for x in values], dtype=np.float64)
    keep = ~np.isnan(v)
    if keep.any():
        rec.send_columns(entity, indexes=_frames(np.asarray(indices)[keep]), columns=rr.Scalars.columns(scalars=v[keep]))


def feedback_text(fb: FeedbackRecord) -> str:
    """One line per frame for the text log: row, mode change and the actions taken."""
    src = "paper" if fb.row_source is RowSource.PAPER else "rule"
    acts = [f"γ={fb.radius_px:.1f}px", f"α={fb.alpha:.3g}", f"β={fb.beta:.3g}",
            "update" if fb.classifier_updated else "no update"]
    if fb.vrv_reset:
        acts.append("reset VR-V (off an occluder)" if fb.vrv_rejected_xy else "reset VR-V")
    if fb.reinitialised:
        acts.append("REINIT")
    if fb.ct_reset:
        acts.append("CT re-learnt at VR-V")
    if fb.report in (Report.LAST_SEEN, Report.TENTATIVE):
        acts.append(f"box: {fb.report.value}")
    mode = fb.mode.value if fb.mode is fb.prev_mode else f"{fb.prev_mode.value}→{fb.mode.value}"
    return f"row {fb.row_id} ({src}) cell {tuple(fb.cell)} [{mode}, {fb.event.value}]: {', '.join(acts)}"


class JpegFrames:
    """The JPEG-compressed colour (and colourised depth) frames of one sequence, compressed once.

    Compression is most of the logging cost (~2 ms a 640×480 frame), and every run over a sequence
    logs the same frames: a live viewer that receives run after run of one sequence keeps one of
    these and pays it once per frame.
    """

    def __init__(self, load: Callable[[int], tuple[np.ndarray, np.ndarray | None]], jpeg_quality: int = 80,
                 colourise: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        if not 1 <= jpeg_quality <= 100:
            raise ValueError(f"export: jpeg_quality expected 1..100, got {jpeg_quality}")
        self.load = load
        self.jpeg_quality = jpeg_quality
        self.colourise = colourise
        self._cache: dict[tuple[int, bool], tuple[bytes, bytes | None]] = {}

    def _jpeg(self, bgr: np.ndarray) -> bytes:
        # OpenCV encodes BGR as it is (rerun's own Image.compress goes through PIL and RGB).
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            raise ValueError(f"export: JPEG encoding failed for a {bgr.shape} {bgr.dtype} image")
        return buf.tobytes()

    def get(self, index: int, *, depth: bool) -> tuple[bytes, bytes | None]:
        """(colour JPEG, depth JPEG or None) of frame ``index``; depth only if asked for and present."""
        hit = self._cache.get((index, depth))
        if hit is None:
            bgr, d = self.load(index)
            dimg = self._jpeg(self.colourise(d)) if depth and d is not None and self.colourise is not None else None
            hit = self._cache[(index, depth)] = (self._jpeg(bgr), dimg)
        return hit


def _measure_path(m: Measure) -> str:
    return "feedback/" + m.field.removesuffix("_px")  # d_cd_px -> feedback/d_cd


def _threshold_path(bound: str) -> str:
    return "threshold/" + bound.removesuffix("_px")  # lambda0_px -> threshold/lambda0


def _measure_view(m: Measure) -> rrb.TimeSeriesView:
    """A measure's plot with its band boundaries: "d_CD (px), λ0, λ1"."""
    unit = f" ({m.unit})" if m.unit else ""
    return rrb.TimeSeriesView(name=", ".join([m.name + unit, *m.symbols()]),
                              contents=["/" + _measure_path(m)] + ["/" + _threshold_path(b) for b in m.bounds])


def blueprint(include_depth: bool = False) -> rrb.Blueprint:
    """The viewer's default layout: the frame with its boxes and the text log beside the three
    measures (each with its thresholds), the fired row, IoU and the run's parameters. Given to the
    sink (``save``/``connect_grpc``) as its default, so it reaches the viewer before any data, and a
    layout the user rearranged stays as it is."""
    frames: list[Any] = [rrb.Spatial2DView(origin="/frame/colour", name="colour: GT, tracker, CT, VR-V")]
    if include_depth:
        frames.append(rrb.Spatial2DView(origin="/frame/depth", name="depth"))
    frames.append(rrb.TextLogView(origin="/feedback/log", name="fired row and actions"))
    plots = [
        *(_measure_view(m) for m in MEASURES),
        rrb.TimeSeriesView(name="Table 1 row", contents=["/feedback/row"]),
        rrb.TimeSeriesView(name="IoU with the GT", contents=["/metrics/iou"]),
    ]
    return rrb.Blueprint(rrb.Horizontal(rrb.Vertical(*frames, row_shares=[3] * (len(frames) - 1) + [1]),
                                        rrb.Vertical(*plots),
                                        rrb.TextDocumentView(origin="/run", name="run"),
                                        column_shares=[5, 4, 2]),
                         collapse_panels=True)


def _check(records: Seq[FrameRecord], include_depth: bool, images: JpegFrames, where: str) -> None:
    if not records:
        raise ValueError(f"{where}: the run has no frames")
    if include_depth and images.colourise is None:
        raise ValueError(f"{where}: include_depth needs a colourise function")


def log_run(
    rec: rr.RecordingStream,
    seq: Sequence,
    records: Seq[FrameRecord],
    *,
    tracker: str,
    params: Any,
    metrics: dict[str, Any] | None = None,
    iou: Seq[float] | np.ndarray | None = None,
    include_depth: bool = False,
    images: JpegFrames,
    where: str = "export",
    before_frame: Callable[[], None] | None = None,
) -> int:
    """Log one run over ``seq`` onto ``rec``, whatever its sink (a file, a viewer's gRPC server).

    Returns the number of frames that carried a feedback record. ``where`` names the destination in
    error messages; ``before_frame`` is called before each frame is logged (a background sender
    waits there while the tracker runs). The table in the module docstring lists what is logged.
    """
    _check(records, include_depth, images, where)
    gt = seq.ground_truth
    info = {"sequence": seq.name, "tracker": tracker, "start_frame": records[0].index,
            "frames": len(records), "params": tparams.to_dict(params) if params is not None else None,
            "metrics": metrics}
    rec.log("run", rr.TextDocument(json.dumps(info, indent=2, default=str), media_type="text/markdown"),
            static=True)
    fb_params = getattr(params, "feedback", None)
    if isinstance(fb_params, FeedbackParams):
        # At the run's first and last frame: the plot draws a flat line across the run (a static
        # value has no time, so a time-series view would not draw it at all).
        ends = [records[0].index, records[-1].index]
        for m in MEASURES:
            for bound, value in zip(m.bounds, m.thresholds(fb_params)):
                _send_scalars(rec, _threshold_path(bound), ends, [value] * 2)
    bad = next((r.index for r in records if not 0 <= r.index < len(seq)), None)
    if bad is not None:
        raise ValueError(f"{where}: record for frame {bad} outside {seq.path} (0..{len(seq) - 1})")
    indices = [r.index for r in records]
    for k in range(0, len(records), IMAGE_CHUNK_FRAMES):
        part = indices[k : k + IMAGE_CHUNK_FRAMES]
        jpegs = []
        for i in part:
            if before_frame is not None:
                before_frame()
            jpegs.append(images.get(i, depth=include_depth))
        rec.send_columns("frame/colour", indexes=_frames(part),
                         columns=rr.EncodedImage.columns(blob=[c for c, _ in jpegs], media_type=["image/jpeg"] * len(part)))
        with_depth = [(i, d) for i, (_, d) in zip(part, jpegs) if d is not None]
        if with_depth:
            rec.send_columns("frame/depth", indexes=_frames([i for i, _ in with_depth]),
                             columns=rr.EncodedImage.columns(blob=[d for _, d in with_depth],
                                                             media_type=["image/jpeg"] * len(with_depth)))
    _send_boxes(rec, "frame/colour/gt", indices,
                [gt[i].box_xywh if gt[i].state is GTState.BOX else None for i in indices], "GT", GT_COLOUR)
    _send_boxes(rec, "frame/colour/tracker", indices, [r.box_xywh for r in records], tracker, TRACKER_COLOUR)
    if iou is not None:
        _send_scalars(rec, "metrics/iou", indices, [float(iou[i]) for i in indices])
    fb = [(r.index, r.detail) for r in records if isinstance(r.detail, FeedbackRecord)]
    if fb:
        fi = [i for i, _ in fb]
        _send_points(rec, "frame/colour/ct", fi, [d.ct_xy for _, d in fb], "CT", CT_COLOUR)
        _send_points(rec, "frame/colour/vrv", fi, [d.vrv_xy for _, d in fb], "VR-V", VRV_COLOUR)
        for m in MEASURES:
            _send_scalars(rec, _measure_path(m), fi, [m.value(d) for _, d in fb])
        _send_scalars(rec, "feedback/row", fi, [float(d.row_id) for _, d in fb])
        rec.send_columns("feedback/log", indexes=_frames(fi), columns=rr.TextLog.columns(
            text=[feedback_text(d) for _, d in fb],
            level=["INFO" if d.mode.value == "tracking" else "WARN" for _, d in fb]))
    return len(fb)


def export_run(
    path: Path,
    seq: Sequence,
    records: Seq[FrameRecord],
    *,
    tracker: str,
    params: Any,
    metrics: dict[str, Any] | None = None,
    iou: Seq[float] | np.ndarray | None = None,
    jpeg_quality: int = 80,
    include_depth: bool = False,
    colourise: Callable[[np.ndarray], np.ndarray] | None = None,
    frames: Callable[[int], tuple[np.ndarray, np.ndarray | None]] | None = None,
) -> ExportSummary:
    """Write ``records`` (one run over ``seq``) to ``path``.

    Args:
        frames: ``i -> (colour_bgr, depth_m)``; defaults to decoding from ``seq`` (pass the app's
            frame cache to avoid decoding again).
        iou: per-frame IoU over the whole sequence (NaN = unscored), logged as ``metrics/iou``.
        colourise: depth → BGR image, required with ``include_depth``.
    """
    path = Path(path)
    where = f"export {path}"
    images = JpegFrames(frames or (lambda i: (seq.load_colour(i), seq.load_depth(i))), jpeg_quality, colourise)
    _check(records, include_depth, images, where)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(APP_ID, recording_id=f"{seq.name}-{tracker}-{records[0].index}")
    rec.save(str(path), default_blueprint=blueprint(include_depth))
    try:
        n_fb = log_run(rec, seq, records, tracker=tracker, params=params, metrics=metrics, iou=iou,
                       include_depth=include_depth, images=images, where=where)
        rec.flush()
    finally:
        rec.disconnect()
    return ExportSummary(path, len(records), n_fb, path.stat().st_size)

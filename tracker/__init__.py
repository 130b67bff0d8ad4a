"""ctrack's tracking algorithms: compressive tracking (CT), improved CT with Kalman prediction, a
VR-V depth tracker and the paper's Table 1 feedback strategy fusing them (Pan, Shi, Guo, Sensors
2015, 15(4), 8232-8252).

This package imports only numpy, OpenCV, filterpy and numba (CT's kernels) and never touches files,
a UI or storage. Where things are:

* the trackers: ``ct`` (its compiled kernels ``ct_kernels``), ``ct_kalman``, ``vrv`` (its candidate features
  ``vrv_features``, their ranking ``vrv_ranking``, the per-frame mean-shift search ``vrv_search``), ``mil``,
  ``static``, and ``rgbd`` (the paper's composition; its per-frame step is ``RGBDTracker.step``: measure →
  decide → apply; the state it carries, one frame's measurements and the record: ``rgbd_state``; the
  appearance half of its recovery test: ``recovery``);
* CT's Kalman filter of the box centre (the paper's eqs. 3–13): ``kalman``;
* Table 1, its measures and bands, and the state machine, as pure functions: ``feedback``, over the
  parameters it declares in ``feedback_params``;
* the target-depth measures on the raw depth image: ``target_depth``; the depth enhancement: ``depth``;
* parameters declared once (``params``), the tracker registry (``registry``), the shared types (``types``),
  small per-frame statistics faster than numpy's generic reductions (``stats``).

    from tracker import registry, run_sequence, BoxXYWH
    trk = registry.create("ct", seed=0)
    for record in run_sequence(trk, ((f.colour_bgr, f.depth_m) for f in frames), BoxXYWH(*box)):
        print(record.index, record.box_xywh)
"""

from tracker import registry
from tracker.params import ParamInfo, describe, from_dict, param, to_dict, validate
from tracker.types import BoxXYWH, FrameRecord, RunStats, StepResult, Tracker, run_sequence

__all__ = [
    "BoxXYWH",
    "FrameRecord",
    "ParamInfo",
    "RunStats",
    "StepResult",
    "Tracker",
    "describe",
    "from_dict",
    "param",
    "registry",
    "run_sequence",
    "to_dict",
    "validate",
]

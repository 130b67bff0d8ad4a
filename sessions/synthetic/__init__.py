"""Synthetic Kinect v1 RGB-D scenarios with exact ground truth: the test, demo and Table-4 data.

No real RGB-D sequence with ground truth exists here, so tests, the demo and the paper's Table 4
experiment (Note, Book, Glove1, Glove2) run on these. ``make_scenario(name, seed, frames)`` returns a
:class:`~sessions.frames.Sequence` that renders frame i on demand; ``write_scenario`` writes one in
ctrack's own layout (``sessions.readers.ctrack``).

Scene
    Textured rectangles in front of a pinhole camera (camera frame: x right, y down, z forward):
    a **background** plane 2.5–4 m away (3.85–4 m for ``approach``), slanted up to 15°, covering the
    view; the **target**, 11–22 cm wide, 1.1–1.9 m away (``approach``: 3.3–3.45 m → 0.95–1.1 m), moving
    and rotating smoothly (roll/yaw/pitch up to 4–40° by scenario); the **holder**, a near-uniform hand
    and forearm strip from just behind the target's lower half down and back towards the unseen body;
    and **occluders**, fronto-parallel textured boards 0.3–0.6 m in front of the target. Textures are
    built in: procedural "dead leaves" images drawn from the seed (:mod:`sessions.synthetic.procedural`),
    with the occlusion edges, flat and striped regions and colour variety of natural images, so CT sees
    natural low-frequency structure; or crops of photographs from any folder (``texture_dir``,
    ``$CTRACK_TEXTURES``), read in place and chosen by seed.

Motion
    Image-space centre paths are smooth Gaussian-process samples (white noise convolved with a
    Gaussian: smooth random accelerations), squashed with tanh so the target stays in view while it
    wanders, then back-projected to 3-D at the target's depth. Scripted events (occluder passes,
    excursions out of view, bursts of fast motion) use smoothstep ramps, placed at seeded fractions of
    the sequence so short test sequences contain them too. The random processes are drawn at (at
    least) the default length and cut, so frame 0 — where trackers start — is the same for any
    ``frames``. Different seeds give different paths, textures, sizes, depths and event timings.

Camera and sensor (:class:`KinectParams`, details and citations in :mod:`sessions.synthetic.kinect`)
    640×480, f_x = f_y = 525 px, principal point (320, 240) in continuous pixel coordinates (pixel c
    spans [c, c+1); OpenCV's index convention is 0.5 less, :attr:`KinectParams.k_opencv`). Depth is
    registered to the colour camera. Depth noise and quantisation live in disparity: 1/Z is rounded
    to steps of m/f = 2.85e-3 m⁻¹ (1/8-px disparity) after adding correlated noise of σ_d′ = 0.5
    steps, so σ_Z ≈ 1.42e-3·Z² m and depth steps grow as Z² (Khoshelham & Elberink, Sensors 2012).
    Readings outside 0.5–4.5 m are 0; the IR projector 7.5 cm along +x leaves a shadow band of
    width f_x·b·(1/Z_near − 1/Z_far) px on the left of nearer objects (0 in depth; a negative
    ``projector_offset_m`` puts it on the right); pixels within 2 px of depth edges drop out with
    probability 0.5. Colour: motion blur along each moving surface's image velocity (exposure half
    the frame interval; not for the near-uniform forearm), optics blur σ = 0.6 px, a slow global
    gain (lighting change, up to ±10 %), Gaussian sensor noise σ = 2 grey levels.

Ground truth (exact: computed from the geometry with the renderer's own rasteriser and z-test)
    * The target's **outline** = the pixels whose centre lies inside its projected rectangle and
      inside the image, whether visible or hidden. **GT box** = the bounding box of the outline in
      pixel-edge coordinates: x = first column, w = last column + 1 − x (0-based floats), so it equals
      the bounding box of :meth:`SyntheticSequence.target_outline_mask`. Unclipped, it is within 1 px of
      the projected outline's continuous box; at the image border it is the box of the part inside.
    * ``FrameFlags.occluded`` = hidden outline pixels / outline pixels (hidden = another surface nearer
      at that pixel: an occluder, or the holder where it passes in front), 0.0 when no outline pixel
      is in the image.
    * ``FrameFlags.out_of_view`` = less than ``OUT_OF_VIEW_FRACTION`` (50 %) of the projected area
      lies inside the image (exact polygon clipping).
    * State **ABSENT** iff no target pixel is visible (fully occluded, fully out of view, or both);
      otherwise a box — a partly visible target, even one flagged out_of_view, keeps its clipped box.
    * ``target_depth_m[i]`` = z of the target's centre in the camera frame.

Scenarios (:data:`SCENARIOS`; default lengths as in the paper)
    ``note`` (600): bursts of fast motion peaking at a seeded 18–24 px/frame, one full occlusion of
    about 30–40 frames by a board that sweeps across, lingers over the target and leaves; ``book`` (600):
    quick random 3-D motion with strong rotation and lighting change; ``glove1`` (600): random motion,
    one board crossing in front and another covering 40–80 % of the target's width then withdrawing;
    ``glove2`` (400): random motion, then out of one side (left, right or top) for 8–14 % of the
    sequence at a hand's pace, then back where it left, wandering on from there; ``approach`` (300): 3.4 m → 1.0 m, the box growing ∝ 1/z.

Cost: construction computes every frame's poses and GT (≈0.5 s for 600 frames); rendering takes a
few ms per frame (two noise banks, ≈15 MB, are made on the first render); only the last rendered
frame is kept.
"""

from sessions.readers.ctrack import FrameFlags
from sessions.synthetic.kinect import KinectParams
from sessions.synthetic.scenarios import (
    LABEL_BACKGROUND,
    LABEL_FIRST_OCCLUDER,
    LABEL_HOLDER,
    LABEL_TARGET,
    SCENARIOS,
    ScenarioSpec,
)
from sessions.synthetic.sequence import (
    MIN_FRAMES,
    OUT_OF_VIEW_FRACTION,
    RenderedFrame,
    SyntheticSequence,
    make_scenario,
    write_scenario,
)
from sessions.synthetic import random_scene  # noqa: E402,F401  registers the ``random`` scene family
from sessions.synthetic.scenarios import FAMILIES

__all__ = [
    "FAMILIES", "FrameFlags", "KinectParams", "LABEL_BACKGROUND", "LABEL_FIRST_OCCLUDER", "LABEL_HOLDER", "LABEL_TARGET", "MIN_FRAMES",
    "OUT_OF_VIEW_FRACTION", "RenderedFrame", "SCENARIOS", "ScenarioSpec", "SyntheticSequence", "make_scenario",
    "write_scenario",
]

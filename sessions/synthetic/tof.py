"""A time-of-flight depth sensor model (Kinect v2 / RealSense L515-like), the second sensor of the ``random`` family.

A ToF camera measures the phase of modulated light per pixel, so unlike structured light
(:mod:`sessions.synthetic.kinect`) it has no projector shadow, little quantisation and noise that grows slowly
with range, but a pixel that straddles a depth edge integrates light from both surfaces and reports a depth in
between: a **flying pixel**. Model, applied to the noise-free inverse depth the renderer produces:

* axial noise ``σ_Z = σ_0 + σ_2·Z²`` (1.25 mm at 1 m, 5 mm at 4 m for the defaults; Fankhauser et al., "Kinect
  v2 for Mobile Robot Navigation: Evaluation and Modeling", ICAR 2015, measured 1.5–4 mm over 1–3 m at the image
  centre), independent per pixel;
* quantisation to ``quantum_m`` (Kinect v2 reports whole millimetres);
* flying pixels: a pixel whose 3×3 neighbourhood spans a jump larger than ``flying_jump_m`` reads, with
  probability ``flying_probability``, ``Z_near + α·(Z_far − Z_near)`` with α uniform in [0, 1];
* readings outside ``min_depth_m``..``max_depth_m`` are 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from tracker.params import param, validate


@dataclass(frozen=True)
class ToFParams:
    """The simulated ToF sensor (defaults: Kinect v2-like)."""

    noise_sd_m: float = param(1.0e-3, unit="m", lo=0.0, hi=0.02, step=1e-4, symbol="σ_0", group="depth",
                              doc="Range-independent part of the axial noise sd. Larger: noisier depth everywhere.")
    noise_sd_quadratic_per_m: float = param(2.5e-4, unit="1/m", lo=0.0, hi=0.005, step=1e-5, symbol="σ_2",
                                            group="depth",
                                            doc="σ_Z grows by σ_2·Z². Larger: far surfaces noisier.")
    quantum_m: float = param(1.0e-3, unit="m", lo=0.0, hi=0.05, step=1e-4, group="depth",
                             doc="Depth quantisation step (Kinect v2: 1 mm). 0: none.")
    flying_jump_m: float = param(0.05, unit="m", lo=0.0, hi=1.0, step=0.01, group="depth",
                                 doc="Depth range within a pixel's 3×3 neighbourhood that makes it a flying-pixel "
                                     "candidate.")
    flying_probability: float = param(0.7, unit="", lo=0.0, hi=1.0, step=0.05, group="depth",
                                      doc="Probability that an edge pixel reads a depth between the two surfaces.")
    min_depth_m: float = param(0.5, unit="m", lo=0.0, hi=2.0, step=0.05, symbol="Z_min", group="depth",
                               doc="Nearest valid reading; nearer surfaces read 0.")
    max_depth_m: float = param(4.5, unit="m", lo=1.0, hi=10.0, step=0.1, symbol="Z_max", group="depth",
                               doc="Farthest valid reading; farther surfaces read 0.")

    def __post_init__(self) -> None:
        validate(self)
        if self.min_depth_m >= self.max_depth_m:
            raise ValueError(f"ToFParams: min_depth_m {self.min_depth_m} must be < max_depth_m {self.max_depth_m}")


_NEIGHBOURHOOD = np.ones((3, 3), np.uint8)


def measure_tof_depth(invz: npt.NDArray[np.float32], noise: npt.NDArray[np.float32], rng: np.random.Generator,
                      params: ToFParams) -> npt.NDArray[np.float32]:
    """Measured depth, H×W float32 metres, 0 = no reading.

    Args:
        invz: noise-free inverse depth of the visible surfaces, 1/m (> 0 everywhere).
        noise: H×W unit-variance white noise (a slice of the sequence's noise bank).
    """
    z = np.reciprocal(invz)
    near = cv2.erode(z, _NEIGHBOURHOOD)
    far = cv2.dilate(z, _NEIGHBOURHOOD)
    edge = np.flatnonzero((far - near) > np.float32(params.flying_jump_m))
    fly = edge[rng.random(edge.size) < params.flying_probability]
    out = z.copy()
    if fly.size:
        alpha = rng.random(fly.size, dtype=np.float32)
        out.ravel()[fly] = near.ravel()[fly] + alpha * (far.ravel()[fly] - near.ravel()[fly])
    # σ_Z = σ_0 + σ_2·Z² (of the surface's true depth: a flying pixel is as noisy as the surfaces it mixes).
    out += (np.float32(params.noise_sd_m) + np.float32(params.noise_sd_quadratic_per_m) * z * z) * noise
    if params.quantum_m > 0:
        q = np.float32(params.quantum_m)
        out = np.rint(out / q) * q
    out[(out < params.min_depth_m) | (out > params.max_depth_m)] = 0.0
    return out.astype(np.float32, copy=False)

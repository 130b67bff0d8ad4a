"""Constant-velocity Kalman filter of the box centre, Pan et al. 2015 eqs. (3)–(13).

State layout (written once, here): ``x = (x, y, ẋ, ẏ)ᵀ`` — the box centre in px (0-based, top-left
image origin) and its velocity in px per frame step ``dt``. Measurement ``z = (x̃, ỹ)ᵀ`` is the
centre CT found.

    X_{n+1} = Φ X_n + β W_n,          Y_{n+1} = H X_{n+1} + α V_n                  (3), (4)
    Φ = [[1,0,dt,0],[0,1,0,dt],[0,0,1,0],[0,0,0,1]],  H = [[1,0,0,0],[0,1,0,0]]    (5), (6)
    predict:  x⁻ = Φ x,   P⁻ = Φ P Φᵀ + β Q                                         (9), (10)
    correct:  K = P⁻ Hᵀ (H P⁻ Hᵀ + α R)⁻¹,  x = x⁻ + K (z − H x⁻),  P = (I − K H) P⁻   (11)–(13)

α and β are per-frame inputs (the feedback strategy changes them every frame), so they are
arguments of :meth:`CentreKalman.predict` / :meth:`CentreKalman.correct`, not fixed at
construction. Q is the discrete white-noise-acceleration matrix with variance ``q`` (the paper
gives no Q; this is the standard choice for a constant-velocity model), R = r·I.

The arithmetic is filterpy's procedural ``predict``/``update`` on plain arrays — no
``KalmanFilter`` object is held, so the state is just (x, P) and can be copied, reset or recorded.
filterpy's update uses the Joseph form of (13), which equals (I − KH)P⁻ for the optimal gain but
stays symmetric positive-definite in floating point. :func:`_predict` and :func:`_update` are those two
functions' operations, in their order, without their argument handling (a third of their time; rgbd
runs five of them a frame); ``tests/test_ct_kalman.py`` checks them bit for bit against filterpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy import dot

from tracker.params import param, validate

H_MATRIX = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])  # eq. (6)
_EYE4 = np.eye(4)


def _predict(x: np.ndarray, P: np.ndarray, F: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """filterpy.kalman.predict(x, P, F, Q) with its defaults (u = 0, B = 1, alpha = 1)."""
    return dot(F, x) + dot(1, 0), dot(dot(F, P), F.T) + Q


def _update(x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray, H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """filterpy.kalman.update(x, P, z, R, H) for a 1-D state and a measurement of H's rows."""
    y = z - dot(H, x)
    S = dot(dot(H, P), H.T) + R
    try:
        K = dot(dot(P, H.T), np.linalg.inv(S))
    except np.linalg.LinAlgError:  # a singular S (α = 0 and a degenerate P): filterpy's fallback
        K = dot(dot(P, H.T), 1.0 / S)
    x = x + dot(K, y)
    I_KH = _EYE4 - dot(K, H)
    return x, dot(dot(I_KH, P), I_KH.T) + dot(dot(K, R), K.T)


@dataclass(frozen=True)
class KalmanParams:
    """Noise model of the centre filter; α and β here are only the defaults of the per-frame inputs."""

    dt: float = param(1.0, lo=0.01, hi=100.0, step=0.1, unit="frame", symbol="Δt", group="kalman",
                      doc="Time step of Φ. Velocities are in px per dt; 1 = one frame.")
    # 16 = (4 px/frame²)²: targets filmed at ~30 fps change speed by a few px per frame. With q = 1 the
    # filter was too stiff for erratic motion (OTB Deer, ~10 px/frame² changes) and lagged; see the
    # note in ct_kalman.py's module docstring.
    q: float = param(16.0, lo=1e-6, hi=1e4, step=0.1, unit="px²/frame⁴", symbol="Q", group="kalman",
                     doc="Acceleration variance of the white-noise-acceleration Q. Larger: follows "
                         "manoeuvres faster, smooths less.")
    r: float = param(4.0, lo=1e-6, hi=1e4, step=0.1, unit="px²", symbol="R", group="kalman",
                     doc="Variance of CT's measured centre (R = r·I). Larger: trusts the motion model more.")
    p0_pos: float = param(4.0, lo=1e-6, hi=1e6, step=1.0, unit="px²", group="kalman",
                          doc="Initial variance of the centre (the initial box is given, so small).")
    p0_vel: float = param(100.0, lo=1e-6, hi=1e6, step=1.0, unit="px²/frame²", group="kalman",
                          doc="Initial variance of the velocity (unknown at start, so large: the first "
                              "measurements set it).")
    alpha: float = param(1.0, lo=0.0, hi=1000.0, step=0.1, symbol="α", group="kalman",
                         doc="Default measurement-noise scale (R used = α·R). Larger: trusts CT less.")
    beta: float = param(1.0, lo=0.0, hi=1000.0, step=0.1, symbol="β", group="kalman",
                        doc="Default process-noise scale (Q used = β·Q). Larger: trusts the motion model less.")

    def __post_init__(self) -> None:
        validate(self)


def transition(dt: float) -> np.ndarray:
    """Φ of eq. (5)."""
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    return f


def process_noise(params: KalmanParams) -> np.ndarray:
    """Q for state order (x, y, ẋ, ẏ): white-noise acceleration per axis, variance q.

    filterpy's ``Q_discrete_white_noise(dim=2, dt, var=q, block_size=2, order_by_dim=False)``, written
    out (the same products, so the same bits): importing filterpy.common loads scipy.linalg, a quarter
    of the start-up before the first tracked frame."""
    dt = params.dt
    per_axis = np.array([[0.25 * dt**4, 0.5 * dt**3], [0.5 * dt**3, dt**2]])  # (position, velocity) of one axis
    q = np.zeros((4, 4))
    for i, value in enumerate(per_axis.ravel()):  # filterpy's order_by_derivative: (x, y, ẋ, ẏ)
        r, c = (i // 2) * 2, (i % 2) * 2
        q[r : r + 2, c : c + 2] = np.eye(2) * value
    return q * params.q


class CentreKalman:
    """The box-centre filter. ``x_prior``/``P_prior`` after :meth:`predict`, ``x_post``/``P_post`` after :meth:`correct`."""

    def __init__(self, params: KalmanParams, xy: tuple[float, float]) -> None:
        self.params = params
        self.F = transition(params.dt)
        self.Q = process_noise(params)
        self.R = params.r * np.eye(2)
        self.reset(xy)

    def reset(self, xy: tuple[float, float]) -> None:
        """Restart at centre ``xy`` with zero velocity and the initial covariance."""
        p = self.params
        self.x = np.array([float(xy[0]), float(xy[1]), 0.0, 0.0])
        self.P = np.diag([p.p0_pos, p.p0_pos, p.p0_vel, p.p0_vel])
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
        self.x_post, self.P_post = self.x.copy(), self.P.copy()

    @property
    def state(self) -> np.ndarray:
        """Current (x, y, ẋ, ẏ), a copy."""
        return self.x.copy()

    def predict(self, beta: float | None = None) -> tuple[float, float]:
        """Eqs. (9)–(10) with Q scaled by β (default: params.beta); returns the prior centre."""
        beta = self.params.beta if beta is None else float(beta)
        if not beta >= 0.0:
            raise ValueError(f"Kalman predict: expected beta >= 0, got {beta}")
        self.x, self.P = _predict(self.x, self.P, self.F, beta * self.Q)
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
        return float(self.x[0]), float(self.x[1])

    def correct(self, z_xy: tuple[float, float], alpha: float | None = None) -> tuple[float, float]:
        """Eqs. (11)–(13) with R scaled by α (default: params.alpha); returns the posterior centre."""
        alpha = self.params.alpha if alpha is None else float(alpha)
        if not alpha >= 0.0:
            raise ValueError(f"Kalman correct: expected alpha >= 0, got {alpha}")
        z = np.array([float(z_xy[0]), float(z_xy[1])])
        self.x, self.P = _update(self.x, self.P, z, alpha * self.R, H_MATRIX)
        self.x_post, self.P_post = self.x.copy(), self.P.copy()
        return float(self.x[0]), float(self.x[1])

"""The centre Kalman filter is the paper's eqs. (9)–(13), with α scaling R and β scaling Q."""

from __future__ import annotations

import numpy as np
import pytest

from tracker.kalman import H_MATRIX, CentreKalman, KalmanParams, process_noise, transition


def test_phi_and_q_layout() -> None:
    f = transition(2.0)
    np.testing.assert_array_equal(f @ np.array([1.0, 2.0, 3.0, 4.0]), [7.0, 10.0, 3.0, 4.0])  # x += ẋ·dt
    q = process_noise(KalmanParams(dt=1.0, q=2.0))
    # White-noise acceleration per axis: [[dt⁴/4, dt³/2], [dt³/2, dt²]]·q, no cross-axis terms.
    np.testing.assert_allclose(q[np.ix_([0, 2], [0, 2])], 2.0 * np.array([[0.25, 0.5], [0.5, 1.0]]))
    np.testing.assert_allclose(q[np.ix_([1, 3], [1, 3])], 2.0 * np.array([[0.25, 0.5], [0.5, 1.0]]))
    assert q[0, 1] == q[0, 3] == q[2, 3] == 0.0


@pytest.mark.parametrize("alpha, beta", [(1.0, 1.0), (3.0, 0.5), (0.2, 4.0)])
def test_predict_and_correct_equal_equations_9_to_13(alpha: float, beta: float) -> None:
    p = KalmanParams(dt=1.0, q=1.5, r=3.0, p0_pos=2.0, p0_vel=50.0)
    kf = CentreKalman(p, (100.0, 50.0))
    phi, q, r, h = transition(1.0), process_noise(p), p.r * np.eye(2), H_MATRIX
    x = np.array([100.0, 50.0, 0.0, 0.0])
    big_p = np.diag([2.0, 2.0, 50.0, 50.0])
    for z in [(104.0, 51.0), (109.0, 52.5), (113.0, 53.0)]:
        x = phi @ x  # (9)
        big_p = phi @ big_p @ phi.T + beta * q  # (10)
        assert kf.predict(beta) == pytest.approx((x[0], x[1]))
        np.testing.assert_allclose(kf.P_prior, big_p)
        k = big_p @ h.T @ np.linalg.inv(h @ big_p @ h.T + alpha * r)  # (11)
        x = x + k @ (np.array(z) - h @ x)  # (12)
        big_p = (np.eye(4) - k @ h) @ big_p  # (13)
        assert kf.correct(z, alpha) == pytest.approx((x[0], x[1]))
        np.testing.assert_allclose(kf.x_post, x)
        np.testing.assert_allclose(kf.P_post, big_p, rtol=1e-9, atol=1e-9)


def test_velocity_is_learnt_and_reset_forgets_it() -> None:
    kf = CentreKalman(KalmanParams(), (0.0, 0.0))
    for n in range(1, 15):
        kf.predict()
        kf.correct((10.0 * n, -5.0 * n))
    assert kf.state[2] == pytest.approx(10.0, abs=0.5) and kf.state[3] == pytest.approx(-5.0, abs=0.5)
    assert kf.predict() == pytest.approx((150.0, -75.0), abs=1.0)
    kf.reset((7.0, 8.0))
    np.testing.assert_array_equal(kf.state, [7.0, 8.0, 0.0, 0.0])


def test_alpha_and_beta_move_the_gain_the_right_way() -> None:
    def first_correction(alpha: float, beta: float) -> float:
        kf = CentreKalman(KalmanParams(), (0.0, 0.0))
        kf.predict(beta)
        return kf.correct((10.0, 0.0), alpha)[0]

    # Larger α: less trust in the measurement; larger β: less trust in the prediction.
    assert first_correction(10.0, 1.0) < first_correction(1.0, 1.0) < first_correction(1.0, 10.0)


def test_negative_scales_and_bad_params_are_rejected() -> None:
    kf = CentreKalman(KalmanParams(), (0.0, 0.0))
    with pytest.raises(ValueError, match="beta"):
        kf.predict(-1.0)
    with pytest.raises(ValueError, match="alpha"):
        kf.correct((0.0, 0.0), -0.5)
    with pytest.raises(ValueError, match="KalmanParams.r"):
        KalmanParams(r=0.0)

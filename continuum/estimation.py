"""Extended Kalman Filter on the three tendon lengths (eq. 8-13, 22), on filterpy.

State x = q = (l1, l2, l3) (eq. 10), input u = dq/dt (eq. 11), transition
x_{k+1} = x_k + dt u_k (eq. 12, so A = I, eq. 16), measurement y = p(q, xi=1)
(eq. 13) with C = J(q, 1) (eq. 17). Each tick predicts with the input, then
updates with the measurement linearised at the *predicted* state, as eq. (22)
is written. filterpy's ``predict_update`` linearises before the prediction, so
it is not used.

Optionally (``iterations > 1``) the update is *iterated* (IEKF): it is
re-linearised at its own result until the step is below ``tol``, each pass
x_{i+1} = x_pred + K_i (y - g(x_i) - C_i (x_pred - x_i)) with C_i = J(x_i, 1),
K_i from C_i; the first pass is eq. (22) exactly. From a prior of 10 mm
against a 0.1 mm tracker the single linearised step of eq. (22) leaves about
1 mm of error while P shrinks to about 0.1 mm, and the filter is
overconfident (mean NEES in the thousands) for the first 1-2 s; the iterated
update is consistent from the first tick (tests/test_estimation.py).

:meth:`TendonEKF.convergence` is the gate the ``safe`` planner waits for: the
estimate is trusted once the tip std from P is small, enough measurements
have confirmed it, and the windowed NIS says the filter's model fits the data.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Deque, Optional

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from . import kinematics
from .params import DEFAULT_D

__all__ = ["TendonEKF", "Convergence", "as_covariance", "NIS_GATE", "MIN_UPDATES"]

#: Windowed mean NIS above this means the filter's model disagrees with the
#: data (R far too small, a jump): the estimate is not trusted. The 99.9 %
#: point of the mean of 40 chi2(3) draws is about 4.6; a factor 3 above it
#: leaves room for a mistuned-but-usable R.
NIS_GATE = 15.0
#: Measurement updates that must have confirmed the estimate before it is
#: trusted (0.25 s at 40 Hz): one tracker reading says little about three lengths.
MIN_UPDATES = 10


@dataclass(frozen=True)
class Convergence:
    """The convergence gate of one tick (:meth:`TendonEKF.convergence`)."""

    tip_sigma: float
    """Std of the estimated tip from P: sqrt of the largest eigenvalue of J P J^T, m."""
    windowed_nis: Optional[float]
    """Mean NIS over the recent updates (None before any)."""
    converged: bool
    """tip_sigma < sigma_gate, at least MIN_UPDATES updates, windowed_nis < NIS_GATE."""


def as_covariance(value, name: str) -> np.ndarray:
    """A scalar (times I) or a 3x3 array -> a symmetric positive definite 3x3.

    Raises ValueError naming ``name`` for a wrong shape, a non-finite entry,
    an asymmetric or a not positive definite matrix.
    """
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = float(arr) * np.eye(3)
    if arr.shape != (3, 3):
        raise ValueError(f"{name} must be a scalar or a 3x3 matrix; got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite; got {arr.tolist()}")
    if not np.allclose(arr, arr.T, rtol=1e-9, atol=0.0):
        raise ValueError(f"{name} must be symmetric; got {arr.tolist()}")
    try:
        np.linalg.cholesky(arr)
    except np.linalg.LinAlgError:
        raise ValueError(f"{name} must be positive definite; got {arr.tolist()}") from None
    return arr


class TendonEKF:
    """The pose estimator of section III.B.

    Parameters
    ----------
    x0 : initial estimate of the tendon lengths, m.
    P0, Q, R : covariances (scalar times I, or 3x3), m^2. R is the filter's
        belief about the tracker and is independent of the simulated noise.
    dt : tick, s.
    d : tendon offset, m.
    nis_window : number of recent ticks the windowed NIS averages over.
    iterations : passes of the measurement update; 1 is eq. (22), more is the
        iterated EKF (stops early once a pass moves the state by < ``tol``).
    tol : step (m, max over tendons) below which the iteration stops. After a
        step of 10 um a re-linearisation would move the state by about
        |step|^2 / d = 7e-9 m, a thousandth of the steady-state std; steady-state
        corrections are a few um, so such ticks take one pass.
    """

    def __init__(
        self,
        x0,
        P0,
        Q,
        R,
        dt: float,
        d: float = DEFAULT_D,
        nis_window: int = 40,
        iterations: int = 1,
        tol: float = 1e-5,
    ):
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (3,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"x0 must be 3 finite tendon lengths; got {x0}")
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds; got {dt}")
        if int(iterations) != iterations or iterations < 1:
            raise ValueError(f"iterations must be a whole number >= 1; got {iterations}")
        self.dt = float(dt)
        self.d = float(d)
        self.iterations = int(iterations)
        self.tol = float(tol)
        ekf = ExtendedKalmanFilter(dim_x=3, dim_z=3, dim_u=3)
        ekf.x = x0.reshape(3, 1).copy()
        ekf.P = as_covariance(P0, "P0").copy()
        ekf.Q = as_covariance(Q, "Q").copy()
        ekf.R = as_covariance(R, "R").copy()
        ekf.F = np.eye(3)
        ekf.B = self.dt * np.eye(3)
        self._ekf = ekf
        self.innovation: Optional[np.ndarray] = None
        """Last innovation y - p(x_pred, 1), m (None before the first update or on dropout)."""
        self.nis: Optional[float] = None
        """Last normalised innovation squared y^T S^-1 y (None on dropout)."""
        self._nis_recent: Deque[float] = deque(maxlen=int(nis_window))
        self.updates = 0
        """Measurement updates accepted so far."""
        self.rejected_updates = 0
        """Updates skipped because they would have made the state non-finite."""

    # ---- parameters, changed live by the app ---------------------------------
    @property
    def Q(self) -> np.ndarray:
        return self._ekf.Q.copy()

    @Q.setter
    def Q(self, value) -> None:
        self._ekf.Q = as_covariance(value, "Q").copy()

    @property
    def R(self) -> np.ndarray:
        return self._ekf.R.copy()

    @R.setter
    def R(self, value) -> None:
        self._ekf.R = as_covariance(value, "R").copy()

    # ---- state ---------------------------------------------------------------
    @property
    def x(self) -> np.ndarray:
        """The estimate of the tendon lengths, (3,), m."""
        return self._ekf.x[:, 0].copy()

    @property
    def P(self) -> np.ndarray:
        """The estimate's covariance, (3, 3), m^2."""
        return self._ekf.P.copy()

    def point(self, xi=1.0) -> np.ndarray:
        """Eq. (28): the estimated backbone point p(x_hat, xi)."""
        return kinematics.position(self._ekf.x[:, 0], xi, self.d)

    def point_covariance(self, xi=1.0) -> np.ndarray:
        """First-order covariance of the estimated point: J P J^T, m^2."""
        J = kinematics.jacobian(self._ekf.x[:, 0], xi, self.d)
        return J @ self._ekf.P @ np.swapaxes(J, -1, -2)

    def windowed_nis(self) -> Optional[float]:
        """Mean NIS over the last ``nis_window`` updates (None before any)."""
        if not self._nis_recent:
            return None
        return float(sum(self._nis_recent) / len(self._nis_recent))

    def tip_sigma(self) -> float:
        """Std of the estimated tip from P: sqrt of the largest eigenvalue of J P J^T, m."""
        return float(math.sqrt(max(np.linalg.eigvalsh(self.point_covariance(1.0))[-1], 0.0)))

    def convergence(self, sigma_gate: float) -> Convergence:
        """The gate: converged when the tip std is below ``sigma_gate`` (m,
        SafetyParams.sigma_gate), at least MIN_UPDATES measurements were
        accepted and the windowed NIS is below NIS_GATE."""
        tip_sigma = self.tip_sigma()
        wnis = self.windowed_nis()
        converged = tip_sigma < sigma_gate and self.updates >= MIN_UPDATES and wnis is not None and wnis < NIS_GATE
        return Convergence(tip_sigma=tip_sigma, windowed_nis=wnis, converged=bool(converged))

    # ---- one tick ------------------------------------------------------------
    def step(self, u, z=None) -> None:
        """Predict with the applied tendon speeds ``u`` (3,), then, if a tip
        measurement ``z`` (3,) is given, update with it linearised at the
        predicted state. A tick with ``z=None`` (dropout) only predicts."""
        u = np.asarray(u, dtype=float).reshape(3, 1)
        if not np.all(np.isfinite(u)):
            raise ValueError(f"u must be finite tendon speeds; got {u.ravel()}")
        ekf = self._ekf
        ekf.predict(u)
        if z is None:
            self.innovation = None
            self.nis = None
            return
        z = np.asarray(z, dtype=float).reshape(3, 1)
        if not np.all(np.isfinite(z)):
            raise ValueError(f"z must be a finite tip position; got {z.ravel()}")
        x_prior, P_prior = ekf.x.copy(), ekf.P.copy()
        try:
            nu, S = self._update(z, x_prior, P_prior)
            ok = bool(np.all(np.isfinite(ekf.x)) and np.all(np.isfinite(ekf.P)) and np.all(np.isfinite(S)))
        except (ValueError, np.linalg.LinAlgError, FloatingPointError):
            ok = False  # e.g. S singular or overflowing under absurd Q/R/P
        if not ok:
            # never let a NaN into the state: keep the prediction instead
            ekf.x, ekf.P = x_prior, P_prior
            self.rejected_updates += 1
            self.innovation = None
            self.nis = None
            return
        # Joseph form keeps P symmetric; symmetrise against round-off anyway
        ekf.P = 0.5 * (ekf.P + ekf.P.T)
        self.innovation = nu
        self.nis = float(nu @ np.linalg.solve(S, nu))
        self._nis_recent.append(self.nis)
        self.updates += 1

    def _update(self, z, x_prior, P_prior):
        """The measurement update (eq. 22), iterated when ``iterations`` > 1.
        Returns the innovation and its covariance at the prediction."""
        ekf = self._ekf
        with np.errstate(over="raise", invalid="raise", divide="raise"):
            ekf.update(z, self._hjacobian, self._hx)
            nu, S = ekf.y[:, 0].copy(), ekf.S.copy()
            for _ in range(self.iterations - 1):
                if np.max(np.abs(ekf.x - x_prior)) < self.tol:
                    break
                x_i = ekf.x.copy()
                H_i = self._hjacobian(x_i)
                h_i = self._hx(x_i)
                ekf.x, ekf.P = x_prior.copy(), P_prior.copy()
                # the measurement linearised about x_i, evaluated at the prior
                ekf.update(z, lambda x, H=H_i: H, lambda x, H=H_i, h=h_i, xi=x_i: h + H @ (x - xi))
                if np.max(np.abs(ekf.x - x_i)) < self.tol:
                    break
        return nu, S

    def _hx(self, x):
        return kinematics.position(x[:, 0], 1.0, self.d).reshape(3, 1)

    def _hjacobian(self, x):
        return kinematics.jacobian(x[:, 0], 1.0, self.d)

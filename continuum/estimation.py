"""Extended Kalman Filter on the tendon lengths (eq. 8-13, 22), on filterpy.

State x = q, the three tendon lengths of each of N segments, base first (3N,
eq. 10), input u = dq/dt (eq. 11), transition x_{k+1} = x_k + dt u_k (eq. 12,
so A = I, eq. 16), measurement y = the positions p(q, xi_j) of the M tracked
points stacked in sensor order (3M,; eq. 13 is M = 1 at the tip xi = 1 of one
segment), with C the stacked Jacobians J(q, xi_j) (eq. 17). The trackers
default to every segment's end (``kinematics.segment_ends``); with fewer
trackers than segments the state is not observable (``observability_rank``).
Each tick predicts with the input, then updates with the measurement
linearised at the *predicted* state, as eq. (22) is written. filterpy's
``predict_update`` linearises before the prediction, so it is not used.

Optionally (``iterations > 1``) the update is *iterated* (IEKF): it is
re-linearised at its own result until the step is below ``tol``, each pass
x_{i+1} = x_pred + K_i (y - g(x_i) - C_i (x_pred - x_i)) with C_i = C(x_i),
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
from typing import Deque, Optional, Sequence, Tuple, Union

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


def as_covariance(value, name: str, size: int = 3, meaning: str = "") -> np.ndarray:
    """A scalar (times I) or a size x size array -> a symmetric positive
    definite size x size matrix.

    Raises ValueError naming ``name`` (and the expected size, explained by
    ``meaning`` when given) for a wrong shape, a non-finite entry, an
    asymmetric or a not positive definite matrix.
    """
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = float(arr) * np.eye(size)
    if arr.shape != (size, size):
        why = f" ({meaning})" if meaning else ""
        raise ValueError(f"{name} must be a scalar or a {size}x{size} matrix{why}; got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite; got {arr.tolist()}")
    if not np.allclose(arr, arr.T, rtol=1e-9, atol=0.0):
        raise ValueError(f"{name} must be symmetric; got {arr.tolist()}")
    try:
        np.linalg.cholesky(arr)
    except np.linalg.LinAlgError:
        raise ValueError(f"{name} must be positive definite; got {arr.tolist()}") from None
    return arr


def _as_state(x0) -> np.ndarray:
    """The initial estimate: 3N finite tendon lengths, N in 1..MAX_SEGMENTS."""
    x0 = np.asarray(x0, dtype=float)
    n_max = kinematics.MAX_SEGMENTS
    if x0.ndim != 1 or x0.size % 3 != 0 or not (3 <= x0.size <= 3 * n_max):
        raise ValueError(
            f"x0 must be 3N tendon lengths (three per segment, N = 1..{n_max} segments, base first); "
            f"got shape {x0.shape}"
        )
    if not np.all(np.isfinite(x0)):
        raise ValueError(f"x0 must be finite tendon lengths; got {x0}")
    return x0


def _as_offsets(d, n: int) -> Union[float, Tuple[float, ...]]:
    """The tendon offset(s): one float for every segment, or a tuple of n.
    One segment always gets a float (so its kinematics runs exactly as the
    single-segment code)."""
    try:
        arr = np.asarray(d, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"d (tendon offset) must be a float or {n} positive numbers of metres; got {d!r}") from None
    if arr.ndim == 1 and arr.size == n:
        if not np.all(np.isfinite(arr) & (arr > 0.0)):
            raise ValueError(f"d (tendon offsets) must be finite positive numbers of metres; got {arr}")
        return float(arr[0]) if n == 1 else tuple(float(v) for v in arr)
    if arr.ndim != 0:
        raise ValueError(f"d must be one float or one per segment ({n}); got shape {arr.shape}")
    if not (math.isfinite(float(arr)) and float(arr) > 0.0):
        raise ValueError(f"d (tendon offset) must be a finite positive number of metres; got {float(arr)}")
    return float(arr)


def _as_sensors(sensors, n: int) -> Tuple[float, ...]:
    """The xi of the tracked points: a non-empty sequence of numbers in [0, n]
    (default: every segment's end)."""
    if sensors is None:
        return kinematics.segment_ends(n)
    try:
        xi = np.asarray(sensors, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"sensors must be a sequence of backbone parameters xi in [0, {n}]; got {sensors!r}") from None
    if xi.ndim != 1 or xi.size == 0:
        raise ValueError(f"sensors must be a non-empty sequence of xi in [0, {n}]; got shape {xi.shape}")
    if not (np.all(np.isfinite(xi)) and xi.min() >= 0.0 and xi.max() <= n):
        raise ValueError(f"sensors must lie in [0, {n}] (0 = base, {n} = tip of {n} segment(s)); got {xi.tolist()}")
    return tuple(float(v) for v in xi)


class TendonEKF:
    """The pose estimator of section III.B, for N segments and M trackers.

    Parameters
    ----------
    x0 : initial estimate of the tendon lengths, (3N,) m, base segment first;
        N (1..8) is taken from its length.
    P0, Q : covariances of the state (scalar times I, or 3N x 3N), m^2.
    R : covariance of the measurement (scalar times I, or 3M x 3M), m^2; the
        filter's belief about the trackers, independent of the simulated noise.
    dt : tick, s.
    d : tendon offset, m: one float (every segment) or N of them.
    nis_window : number of recent ticks the windowed NIS averages over.
    iterations : passes of the measurement update; 1 is eq. (22), more is the
        iterated EKF (stops early once a pass moves the state by < ``tol``).
    tol : step (m, max over tendons) below which the iteration stops. After a
        step of 10 um a re-linearisation would move the state by about
        |step|^2 / d = 7e-9 m, a thousandth of the steady-state std; steady-state
        corrections are a few um, so such ticks take one pass.
    sensors : the xi in [0, N] of the M tracked points, in the order their
        positions are stacked in z (default: every segment's end, so the tip
        alone for one segment).
    """

    def __init__(
        self,
        x0,
        P0,
        Q,
        R,
        dt: float,
        d: Union[float, Sequence[float]] = DEFAULT_D,
        nis_window: int = 40,
        iterations: int = 1,
        tol: float = 1e-5,
        sensors=None,
    ):
        x0 = _as_state(x0)
        n = x0.size // 3
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a positive number of seconds; got {dt}")
        if int(iterations) != iterations or iterations < 1:
            raise ValueError(f"iterations must be a whole number >= 1; got {iterations}")
        self.dt = float(dt)
        self.d = _as_offsets(d, n)
        self.iterations = int(iterations)
        self.tol = float(tol)
        self._n = n
        self._sensors = _as_sensors(sensors, n)
        # one tracker: a float xi, so one segment takes the single-segment fast path
        self._xi = self._sensors[0] if len(self._sensors) == 1 else np.array(self._sensors)
        dim_x, dim_z = 3 * n, 3 * len(self._sensors)
        ekf = ExtendedKalmanFilter(dim_x=dim_x, dim_z=dim_z, dim_u=dim_x)
        ekf.x = x0.reshape(dim_x, 1).copy()
        ekf.P = self._state_covariance(P0, "P0").copy()
        ekf.Q = self._state_covariance(Q, "Q").copy()
        ekf.R = self._measurement_covariance(R).copy()
        ekf.F = np.eye(dim_x)
        ekf.B = self.dt * np.eye(dim_x)
        self._ekf = ekf
        self.innovation: Optional[np.ndarray] = None
        """Last innovation y - h(x_pred), (3M,) m (None before the first update or on dropout)."""
        self.nis: Optional[float] = None
        """Last normalised innovation squared y^T S^-1 y (None on dropout)."""
        self._nis_recent: Deque[float] = deque(maxlen=int(nis_window))
        self.updates = 0
        """Measurement updates accepted so far."""
        self.rejected_updates = 0
        """Updates skipped because they would have made the state non-finite."""

    # ---- sizes -----------------------------------------------------------------
    @property
    def n_segments(self) -> int:
        """N, the number of segments (the state holds 3N tendon lengths)."""
        return self._n

    @property
    def sensors(self) -> Tuple[float, ...]:
        """The xi of the M tracked points, in the order of z."""
        return self._sensors

    def _state_covariance(self, value, name: str) -> np.ndarray:
        n = self.n_segments
        return as_covariance(value, name, 3 * n, f"3 per segment, {n} segment{'s' if n > 1 else ''}")

    def _measurement_covariance(self, value) -> np.ndarray:
        m = len(self._sensors)
        return as_covariance(value, "R", 3 * m, f"3 per tracked point, {m} point{'s' if m > 1 else ''}")

    # ---- parameters, changed live by the app ---------------------------------
    @property
    def Q(self) -> np.ndarray:
        return self._ekf.Q.copy()

    @Q.setter
    def Q(self, value) -> None:
        self._ekf.Q = self._state_covariance(value, "Q").copy()

    @property
    def R(self) -> np.ndarray:
        return self._ekf.R.copy()

    @R.setter
    def R(self, value) -> None:
        self._ekf.R = self._measurement_covariance(value).copy()

    # ---- state ---------------------------------------------------------------
    @property
    def x(self) -> np.ndarray:
        """The estimate of the tendon lengths, (3N,), m."""
        return self._ekf.x[:, 0].copy()

    @property
    def P(self) -> np.ndarray:
        """The estimate's covariance, (3N, 3N), m^2."""
        return self._ekf.P.copy()

    def point(self, xi=None) -> np.ndarray:
        """Eq. (28): the estimated backbone point p(x_hat, xi); xi in [0, N]
        (a float or (K,)), default the tip xi = N."""
        xi = float(self.n_segments) if xi is None else xi
        return kinematics.position(self._ekf.x[:, 0], xi, self.d)

    def point_covariance(self, xi=None) -> np.ndarray:
        """First-order covariance of the estimated point(s): J P J^T, m^2;
        xi as in :meth:`point`."""
        xi = float(self.n_segments) if xi is None else xi
        J = kinematics.jacobian(self._ekf.x[:, 0], xi, self.d)
        return J @ self._ekf.P @ np.swapaxes(J, -1, -2)

    def nees(self, q_true) -> float:
        """Normalised estimation error squared (x - q)^T P^-1 (x - q) against
        the true tendon lengths ``q_true`` (3N,); inf when P is singular."""
        q_true = np.asarray(q_true, dtype=float)
        if q_true.size != self._ekf.dim_x or not np.all(np.isfinite(q_true)):
            raise ValueError(f"q_true must have {self._ekf.dim_x} finite entries (3 per segment); got {q_true.ravel()}")
        err = self._ekf.x[:, 0] - q_true.reshape(-1)
        try:
            return float(err @ np.linalg.solve(self._ekf.P, err))
        except np.linalg.LinAlgError:
            return math.inf

    def observability_rank(self) -> int:
        """Rank of the stacked tracker Jacobians at the estimate
        (``kinematics.observability``): 3N when every tendon length is
        observable, less with too few trackers (3 for a tip-only tracker on
        two segments)."""
        return int(kinematics.observability(self._ekf.x[:, 0], self.d, self._sensors)[1])

    def windowed_nis(self) -> Optional[float]:
        """Mean NIS over the last ``nis_window`` updates (None before any)."""
        if not self._nis_recent:
            return None
        return float(sum(self._nis_recent) / len(self._nis_recent))

    def tip_sigma(self) -> float:
        """Std of the estimated tip (xi = N) from P: sqrt of the largest eigenvalue of J P J^T, m."""
        return float(math.sqrt(max(np.linalg.eigvalsh(self.point_covariance(float(self.n_segments)))[-1], 0.0)))

    def convergence(self, sigma_gate: float) -> Convergence:
        """The gate: converged when the tip std is below ``sigma_gate`` (m,
        SafetyParams.sigma_gate), at least MIN_UPDATES measurements were
        accepted and the windowed NIS is below NIS_GATE."""
        tip_sigma = self.tip_sigma()
        wnis = self.windowed_nis()
        converged = tip_sigma < sigma_gate and self.updates >= MIN_UPDATES and wnis is not None and wnis < NIS_GATE
        return Convergence(tip_sigma=tip_sigma, windowed_nis=wnis, converged=bool(converged))

    # ---- one tick ------------------------------------------------------------
    def _as_input(self, u) -> np.ndarray:
        dim_x = self._ekf.dim_x
        u = np.asarray(u, dtype=float)
        if u.size != dim_x:
            raise ValueError(f"u must be {dim_x} tendon speeds (3 per segment); got shape {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError(f"u must be finite tendon speeds; got {u.ravel()}")
        return u.reshape(dim_x, 1)

    def _as_measurement(self, z) -> np.ndarray:
        dim_z = self._ekf.dim_z
        z = np.asarray(z, dtype=float)
        if self._sensors == (float(self.n_segments),):
            what = "tip position"
        else:
            what = f"position of the points at xi = {self._sensors}"
        if z.size != dim_z:
            raise ValueError(f"z must be the {dim_z} coordinates of the {what} (3 per tracked point); got {z.shape}")
        if not np.all(np.isfinite(z)):
            raise ValueError(f"z must be a finite {what}; got {z.ravel()}")
        return z.reshape(dim_z, 1)

    def step(self, u, z=None) -> None:
        """Predict with the applied tendon speeds ``u`` (3N,), then, if a
        measurement ``z`` (3M,: the tracked points' positions stacked in
        sensor order) is given, update with it linearised at the predicted
        state. A tick with ``z=None`` (dropout) only predicts. A bad u or z
        raises ValueError before anything changes."""
        u = self._as_input(u)
        z = None if z is None else self._as_measurement(z)
        ekf = self._ekf
        ekf.predict(u)
        if z is None:
            self.innovation = None
            self.nis = None
            return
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
        """The tracked points' positions at state x (3N, 1), stacked: (3M, 1)."""
        return kinematics.position(x[:, 0], self._xi, self.d).reshape(self._ekf.dim_z, 1)

    def _hjacobian(self, x):
        """Their stacked Jacobians, (3M, 3N)."""
        return kinematics.jacobian(x[:, 0], self._xi, self.d).reshape(self._ekf.dim_z, self._ekf.dim_x)

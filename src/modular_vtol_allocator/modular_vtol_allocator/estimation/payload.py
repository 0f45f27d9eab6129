"""Online estimate of an added point-mass payload from odometry and the module wrench.

The nominal vehicle (mass M0, inertia J0 about its centre of mass o, body FRD) picks up
a point mass ``m_p`` at ``r_p`` (structure frame FRD, relative to o). With the first
moment ``s = m_p r_p`` the loaded centre of mass is ``c = s / (M0 + m_p)`` from o, and
eq. (9), written for the reference point o (odometry of o; ``b = R^T (dv/dt - g e3)`` the
specific force, body FRD, and ``[f; tau]`` the modules' wrench about o), is linear in
``theta = [m_p, s]``::

    f - M0 b                 = m_p b + (skew(w_dot) + skew(w)^2) s        force (3 rows)
    tau - J0 w_dot - w x J0 w = s x b = -skew(b) s                         torque about o (3 rows)

The torque rows are the quasi-static balance (the modules hold the payload's weight
and inertial load, ``tau = -s x R^T (g e3 - dv/dt)``) plus the rigid-body terms of the
nominal vehicle. Left out: the payload's own inertia about o, ``m_p (|r_p|^2 I - r_p r_p^T)``,
second order in the offset (1.3e-3 kg m^2 for 0.5 kg at 5 cm, against J0 ~ 1 kg m^2).

Estimation: every term of both balances goes through the same first-order filter
(:class:`~.motion.FirstOrderFilter`, filtered derivatives without differentiating), then
exponentially weighted least squares in information form with a prior (recursive least
squares with forgetting, which forgets towards the prior)::

    Lambda_k = l Lambda_{k-1} + (1 - l) Lambda_0 + Phi^T W Phi,      l = exp(-dt / memory)
    eta_k    = l eta_{k-1}    + (1 - l) Lambda_0 theta_0 + Phi^T W y,    theta_k = Lambda_k^-1 eta_k

with W the inverse variances of the force and torque rows. A direction the data does not
excite keeps the prior's information (no covariance wind-up) and its estimate returns to
the prior; the covariance is ``Lambda^-1`` scaled by the running mean of the normalised
squared prediction error (the noise actually seen).

Observability: in hover ``b = -g e3``, so the force rows give ``m_p`` and the torque rows
give ``s x e3``, i.e. ``s_x`` and ``s_y``; ``s_z`` (the offset along the thrust axis)
enters only through ``b_x, b_y`` (lateral acceleration or tilt) and the angular terms, so
**r_p along the thrust axis is not observable in hover**. The prior holds it:
``s_z - m_p z0 ~ N(0, sigma_z^2)`` with ``z0`` the prior height (default 0, the nominal
centre of mass's height) and a tight ``sigma_z``. :attr:`PayloadEstimate.observable` says,
per parameter, whether the data has taken over (posterior variance below
:data:`OBSERVABLE_VARIANCE_RATIO` of the prior's).

Convergence (:attr:`PayloadEstimate.converged`): the standard deviations of the mass and
of the lateral offset below their tolerances, and the estimates within the same
tolerances over the last ``stability_window`` s. The estimated vehicle
(``Vehicle.with_payload``) re-checks Assumption 1 (eq. 15) and 2 (eq. 20).

>>> import numpy as np
>>> from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring
>>> from modular_vtol_model.model.state import RigidBodyState
>>> nominal = ring(PROTOTYPE_MODULE, 3, 0.7)
>>> estimator = PayloadEstimator(nominal)
>>> g = nominal.gravity
>>> for k in range(400):   # hover with 0.5 kg at x = +5 cm: more thrust, a pitch-up torque
...     estimate = estimator.update(k * 0.005, RigidBodyState(), [0, 0, -5.0 * g, 0, 0.025 * g, 0])
>>> round(estimate.mass, 6), estimate.offset.round(6).tolist(), estimate.observable
(0.5, [0.05, 0.0, 0.0], (True, True, True, False))
>>> estimate.converged, estimate.assumption2()
(True, False)
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from modular_vtol_allocator.estimation.motion import FirstOrderFilter, MotionDifferencer, cross, skew
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.state import RigidBodyState
from modular_vtol_model.model.validation import finite_vector
from modular_vtol_model.model.vehicle import Payload, Vehicle

#: Parameters: ``[m_p (kg), s_x, s_y, s_z (kg m)]``, ``s = m_p r_p``.
PARAMETERS = 4

#: A parameter counts as observable when the data has cut its variance below this
#: fraction of the prior's: the data then holds three quarters of its information.
OBSERVABLE_VARIANCE_RATIO = 0.25

#: A payload is reported (and its offset, s / m_p, defined) once its mass exceeds this
#: many of its standard deviations (and ``min_mass``): 3 sigma, a one-sided 0.1 % chance
#: of reporting noise around zero as a payload.
DETECTION_SIGMAS = 3.0


@dataclass(frozen=True)
class PayloadEstimatorOptions:
    """Settings of :class:`PayloadEstimator`.

    Attributes:
        filter_time_constant: tau of the filter on every balance term (s).
        memory: forgetting time constant (s): data older than this weighs e^-1.
        force_noise: standard deviation of a force-balance row (N): gusts, sensors.
        torque_noise: the same for a torque row (N m).
        prior_mass_std: prior standard deviation of m_p (kg), about 0: weak.
        prior_moment_std: prior standard deviation of s_x, s_y (kg m), about 0: weak.
        prior_height: z0, the prior height of the payload (m, structure FRD, from the
            nominal centre of mass; + is below).
        prior_height_moment_std: standard deviation of ``s_z - m_p z0`` (kg m): tight, it
            holds the unobservable height in hover (0.005 kg m: 1 cm at 0.5 kg).
        min_mass: smallest payload reported (kg).
        mass_tolerance: convergence bound on the mass's standard deviation and on its
            spread over the stability window (kg).
        offset_tolerance: the same for each lateral offset (m).
        stability_window: s.
    """

    filter_time_constant: float = 0.05
    memory: float = 0.25
    force_noise: float = 0.2
    torque_noise: float = 0.02
    prior_mass_std: float = 5.0
    prior_moment_std: float = 0.5
    prior_height: float = 0.0
    prior_height_moment_std: float = 0.005
    min_mass: float = 0.02
    mass_tolerance: float = 0.01
    offset_tolerance: float = 0.005
    stability_window: float = 0.25

    def __post_init__(self) -> None:
        if not (math.isfinite(self.filter_time_constant) and self.filter_time_constant >= 0):
            raise ModelError(f'filter_time_constant must be finite and >= 0, got {self.filter_time_constant!r}')
        if not math.isfinite(self.prior_height):
            raise ModelError(f'prior_height must be finite, got {self.prior_height!r}')
        positive = (
            'memory', 'force_noise', 'torque_noise', 'prior_mass_std', 'prior_moment_std', 'prior_height_moment_std',
            'min_mass', 'mass_tolerance', 'offset_tolerance', 'stability_window',
        )  # fmt: skip
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ModelError(f'{name} must be finite and > 0, got {value!r}')


@dataclass(frozen=True, eq=False)
class PayloadEstimate:
    """The payload estimate after one sample.

    Attributes:
        time: s.
        mass: m_p (kg); may be ~0 or slightly negative without a payload.
        mass_std: its standard deviation (kg).
        offset: r_p, structure frame FRD from the nominal centre of mass (m), (3,); the
            prior ``[0, 0, z0]`` until a payload is detected.
        offset_std: standard deviations of ``offset`` (m), (3,); the prior's scaled by
            1 / min_mass until a payload is detected.
        observable: (mass, offset x, offset y, offset z): the data, not the prior,
            determines it (in hover the last is False).
        detected: m_p is above ``min_mass`` and :data:`DETECTION_SIGMAS` standard deviations.
        converged: see the module docstring.
        nominal: the vehicle without the estimated payload.
    """

    time: float
    mass: float
    mass_std: float
    offset: NDArray[np.float64]
    offset_std: NDArray[np.float64]
    observable: tuple[bool, bool, bool, bool]
    detected: bool
    converged: bool
    nominal: Vehicle = field(repr=False)

    @property
    def payload(self) -> Payload | None:
        """The payload on the structure (structure frame), combined into one point mass with
        any payload the nominal vehicle carries (exact mass and centre of mass); None when
        nothing is detected."""
        if not self.detected:
            return self.nominal.payload
        position = self.nominal.center_of_mass + self.offset
        known = self.nominal.payload
        if known is None:
            return Payload(mass=self.mass, position=position)
        total = known.mass + self.mass
        return Payload(mass=total, position=(known.mass * np.asarray(known.position) + self.mass * position) / total)

    @cached_property
    def vehicle(self) -> Vehicle:
        """The estimated vehicle: the nominal one with :attr:`payload`."""
        return self.nominal.with_payload(self.payload)

    @property
    def center_of_mass_shift(self) -> NDArray[np.float64]:
        """Estimated centre of mass minus the nominal one, structure frame FRD (m), (3,)."""
        shift: NDArray[np.float64] = self.vehicle.center_of_mass - self.nominal.center_of_mass
        return shift

    def assumption1(self) -> bool:
        """Assumption 1 (eq. 15) for the estimated vehicle: its centre of mass is the module centroid."""
        return self.vehicle.assumption1()

    def assumption2(self) -> bool:
        """Assumption 2 (eq. 20) for the estimated vehicle: its body z axis passes through the centroid."""
        return self.vehicle.assumption2()


class PayloadEstimator:
    """Recursive estimate of ``m_p`` and ``r_p`` (see the module docstring).

    Call :meth:`update` once per odometry sample, at the controller rate.

    Args:
        vehicle: the nominal vehicle (M0, J0, its centre of mass is the reference point o);
            a payload it already carries counts as known.
        options: filter, memory, noise, prior, convergence settings.
    """

    def __init__(self, vehicle: Vehicle, options: PayloadEstimatorOptions | None = None) -> None:
        self.vehicle = vehicle
        self.options = options or PayloadEstimatorOptions()
        o = self.options
        self._mass = vehicle.total_mass
        self._inertia = np.array(vehicle.inertia, dtype=np.float64)
        self._weights = np.repeat([1.0 / o.force_noise**2, 1.0 / o.torque_noise**2], 3)
        height = np.array([-o.prior_height, 0.0, 0.0, 1.0])  # s_z - m_p z0
        self._prior_information = (
            np.diag([1.0 / o.prior_mass_std**2, 1.0 / o.prior_moment_std**2, 1.0 / o.prior_moment_std**2, 0.0])
            + np.outer(height, height) / o.prior_height_moment_std**2
        )
        self._prior_variance = np.diag(np.linalg.inv(self._prior_information)).copy()
        self._motion = MotionDifferencer(vehicle.gravity)
        self._filter = FirstOrderFilter(o.filter_time_constant)
        self._history: deque[tuple[float, bool, float, float, float]] = deque()
        self.reset()

    def reset(self) -> None:
        """Back to the prior (no payload), forgetting every sample."""
        self._information = self._prior_information.copy()
        self._vector = np.zeros(PARAMETERS)  # Lambda_0 theta_0, theta_0 = 0
        self._theta = np.zeros(PARAMETERS)
        self._noise_scale = 1.0
        self._motion.reset()
        self._filter.reset()
        self._history.clear()
        self._estimate = self._summarise(0.0)

    @property
    def estimate(self) -> PayloadEstimate:
        """The latest estimate (the prior's before two samples)."""
        return self._estimate

    def update(self, time: float, state: RigidBodyState, wrench: ArrayLike) -> PayloadEstimate:
        """One odometry sample and the module wrench sent with it.

        Args:
            time: sample time (s), increasing.
            state: odometry of the nominal centre of mass (world NED, body FRD).
            wrench: ``[f; tau]`` the modules make from this sample to the next, about the
                nominal centre of mass, nominal body FRD (N, N m), (6,): the allocator's
                achieved wrench ``B_FA w`` (eq. 10).

        Raises:
            ModelError: a non-finite number or a time not after the previous one (the
                estimator is unchanged).
        """
        held = finite_vector(wrench, 6, 'wrench')
        interval = self._motion.push(time, state, held)
        if interval is None:
            self._estimate = self._summarise(float(time))
            return self._estimate
        b, w, w_dot = interval.specific_force, interval.angular_velocity, interval.angular_acceleration
        force, torque = interval.inputs[:3], interval.inputs[3:]
        rows = np.zeros((6, 1 + PARAMETERS))  # [y | Phi]
        rows[:3, 0] = force - self._mass * b
        rows[3:, 0] = torque - self._inertia @ w_dot - cross(w, self._inertia @ w)
        rows[:3, 1] = b
        spin = skew(w)
        rows[:3, 2:] = skew(w_dot) + spin @ spin
        rows[3:, 2:] = -skew(b)
        filtered = self._filter.update(rows, interval.dt)
        y, phi = filtered[:, 0], filtered[:, 1:]
        o = self.options
        forget = math.exp(-interval.dt / o.memory)
        error = y - phi @ self._theta
        self._noise_scale = forget * self._noise_scale + (1.0 - forget) * float(error @ (self._weights * error)) / 6
        weighted = phi.T * self._weights
        self._information = forget * self._information + (1.0 - forget) * self._prior_information + weighted @ phi
        self._vector = forget * self._vector + weighted @ y  # the prior's part, Lambda_0 theta_0, is 0
        self._theta = np.asarray(np.linalg.solve(self._information, self._vector), dtype=np.float64)
        self._estimate = self._summarise(interval.time)
        return self._estimate

    def _summarise(self, time: float) -> PayloadEstimate:
        """The estimate of the current information, its flags, and the stability history."""
        o = self.options
        unscaled = np.linalg.inv(self._information)
        covariance = self._noise_scale * unscaled
        mass = float(self._theta[0])
        mass_std = math.sqrt(covariance[0, 0])
        moment = self._theta[1:]
        detected = mass > max(o.min_mass, DETECTION_SIGMAS * mass_std)
        if detected:
            jacobian = np.hstack([-moment[:, None] / mass**2, np.eye(3) / mass])  # d(s / m_p) / d theta
            offset = moment / mass
            offset_std = np.sqrt(np.diag(jacobian @ covariance @ jacobian.T))
        else:
            offset = np.array([0.0, 0.0, o.prior_height])
            offset_std = np.sqrt(covariance.diagonal()[1:]) / o.min_mass
        ratio = unscaled.diagonal() / self._prior_variance
        observable = tuple(bool(r < OBSERVABLE_VARIANCE_RATIO) for r in ratio)
        precise = mass_std <= o.mass_tolerance and (not detected or float(offset_std[:2].max()) <= o.offset_tolerance)
        history = self._history
        history.append((time, detected, mass, float(offset[0]), float(offset[1])))
        while len(history) > 1 and time - history[1][0] >= o.stability_window:
            history.popleft()
        converged = precise and self._stable(time)
        return PayloadEstimate(
            time=time, mass=mass, mass_std=mass_std, offset=offset, offset_std=offset_std,
            observable=(observable[0], observable[1], observable[2], observable[3]), detected=detected,
            converged=converged, nominal=self.vehicle,
        )  # fmt: skip

    def _stable(self, time: float) -> bool:
        """Whether the history spans the stability window and stays within the tolerances."""
        o = self.options
        history = self._history
        if time - history[0][0] < o.stability_window:
            return False
        detected = {entry[1] for entry in history}
        if len(detected) > 1:
            return False
        values = np.array([entry[2:] for entry in history])
        spread = values.max(axis=0) - values.min(axis=0)
        return bool(spread[0] <= o.mass_tolerance and (not history[0][1] or spread[1:].max() <= o.offset_tolerance))


__all__ = ['OBSERVABLE_VARIANCE_RATIO', 'PayloadEstimate', 'PayloadEstimator', 'PayloadEstimatorOptions']

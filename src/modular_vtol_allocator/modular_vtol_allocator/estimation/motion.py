"""Both sides of eq. (9) from odometry sampled at the controller rate.

The module inputs sent at sample k-1 are held until sample k (zero-order hold), so over
that interval eq. (9), averaged, reads::

    M (v_k - v_{k-1}) / dt - M g e3 = R f_c + f_d           world NED (N)
    J (w_k - w_{k-1}) / dt + w x J w = tau_c + tau_d         body FRD (N m)

The finite differences are the interval's mean accelerations (no numerical
differentiation of a filtered signal); R and w are taken at the interval's midpoint, as
the mean of its ends (second order in dt). :class:`MotionDifferencer` pairs each interval
with the inputs held over it. :class:`FirstOrderFilter` is the low-pass
``H(s) = 1 / (tau s + 1)``, discretised exactly, that the estimators apply alike to every
term of a balance: if ``y = Phi theta`` holds sample by sample with a constant theta, the
filtered ``H[y] = H[Phi] theta`` holds too (H is linear), so the filtered derivatives stay
consistent with the filtered wrench.

>>> import numpy as np
>>> from modular_vtol_model.model.state import RigidBodyState
>>> motion = MotionDifferencer(gravity=9.81)
>>> motion.push(0.0, RigidBodyState(), inputs=[1.0]) is None          # the first sample
True
>>> falling = RigidBodyState(velocity=np.array([0.0, 0.0, 0.0981]))
>>> interval = motion.push(0.01, falling, inputs=[2.0])               # 9.81 m/s^2 down: free fall
>>> interval.specific_force.round(12).tolist(), interval.inputs.tolist()
([0.0, 0.0, 0.0], [1.0])
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.state import RigidBodyState
from modular_vtol_model.model.validation import finite_array, finite_number, finite_vector


def skew(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """``skew(x)``, (3, 3), with ``skew(x) y = x x y`` (docs/model.md, eq. 9), x in any frame."""
    return np.array([[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]])


def cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``a x b`` of two 3-vectors in the same frame (numpy's ``cross`` costs ~35 us a call)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@dataclass(frozen=True, eq=False)
class MotionInterval:
    """The motion between two consecutive odometry samples and the inputs held over it.

    Attributes:
        time: end of the interval (s).
        dt: its length (s), > 0.
        rotation: R at the midpoint (mean of the ends), body FRD -> world NED, (3, 3).
        specific_force: ``R^T (dv/dt - g e3)``, body FRD (m/s^2), (3,): ``f_c / M`` of
            eq. (9) without disturbance; ``-g e3`` in hover.
        angular_velocity: omega at the midpoint, body FRD (rad/s), (3,).
        angular_acceleration: ``d omega / dt``, body FRD (rad/s^2), (3,).
        inputs: what the caller gave with the sample that opened the interval (a copy).
    """

    time: float
    dt: float
    rotation: NDArray[np.float64]
    specific_force: NDArray[np.float64]
    angular_velocity: NDArray[np.float64]
    angular_acceleration: NDArray[np.float64]
    inputs: NDArray[np.float64]


class MotionDifferencer:
    """Consecutive odometry samples -> :class:`MotionInterval` (see the module docstring).

    Args:
        gravity: g (m/s^2), along +z of world NED.
    """

    def __init__(self, gravity: float) -> None:
        self.gravity = finite_number(gravity, 'gravity')
        self._last: tuple[float, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]
        self._has_last = False

    def reset(self) -> None:
        """Forget the last sample: the next one opens a new interval."""
        self._has_last = False

    def push(self, time: float, state: RigidBodyState, inputs: ArrayLike) -> MotionInterval | None:
        """Take the sample at ``time`` (s) and the inputs sent with it (held until the
        next sample); return the interval it closes (None for the first sample).

        Raises:
            ModelError: a non-finite number, or a time not after the previous one
                (the previous sample is kept).
        """
        t = finite_number(time, 'odometry time')
        velocity = finite_vector(state.velocity, 3, 'odometry velocity')
        rotation = finite_array(state.rotation, (3, 3), 'odometry rotation')
        omega = finite_vector(state.angular_velocity, 3, 'odometry angular velocity')
        held = np.array(finite_vector(inputs, None, 'inputs'))
        interval = None
        if self._has_last:
            t0, v0, r0, w0, u0 = self._last
            dt = t - t0
            if not dt > 0.0:
                raise ModelError(f'odometry time must increase, got {t!r} after {t0!r}')
            middle = 0.5 * (r0 + rotation)
            acceleration = (velocity - v0) / dt
            acceleration[2] -= self.gravity
            interval = MotionInterval(
                time=t, dt=dt, rotation=middle, specific_force=middle.T @ acceleration,
                angular_velocity=0.5 * (w0 + omega), angular_acceleration=(omega - w0) / dt, inputs=u0,
            )  # fmt: skip
        self._last = (t, velocity, rotation, omega, held)
        self._has_last = True
        return interval


class FirstOrderFilter:
    """``H(s) = 1 / (tau s + 1)`` on an array signal, exact for a signal held over each
    step: ``y += (1 - exp(-dt / tau)) (x - y)``; the first sample sets ``y = x``.

    Args:
        time_constant: tau (s), >= 0; 0 passes the signal through.

    >>> f = FirstOrderFilter(0.1)
    >>> f.update(np.array([1.0]), 0.01).tolist(), round(float(f.update(np.array([2.0]), 0.1)[0]), 4)
    ([1.0], 1.6321)
    """

    def __init__(self, time_constant: float) -> None:
        tau = finite_number(time_constant, 'filter time constant')
        if tau < 0.0:
            raise ModelError(f'filter time constant must be >= 0 s, got {tau!r}')
        self.time_constant = tau
        self.value: NDArray[np.float64] | None = None

    def reset(self) -> None:
        """Forget the signal: the next sample sets the output."""
        self.value = None

    def update(self, sample: NDArray[np.float64], dt: float, weight: float = 1.0) -> NDArray[np.float64]:
        """Filter one sample held over ``dt`` (s); returns the output (a copy). ``weight`` in
        [0, 1] scales the sample's step: 1 the filter above, 0 the sample ignored (once
        there is an output)."""
        if self.value is None or self.time_constant == 0.0:
            self.value = np.array(sample, dtype=np.float64)
        else:
            self.value += -weight * math.expm1(-dt / self.time_constant) * (sample - self.value)
        return self.value.copy()


__all__ = ['FirstOrderFilter', 'MotionDifferencer', 'MotionInterval', 'cross', 'skew']

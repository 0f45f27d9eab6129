"""Detection and isolation of a stopped fan or a stuck actuator from the wrench residual.

Residual, body FRD (N, N m), per odometry interval (:mod:`.motion`)::

    r = B_FA w(u_cmd) - [M b; J w_dot + w x J w],        b = R^T (dv/dt - g e3)

``w(u)`` the module wrenches of eq. (2) at the commanded thrust, ``B_FA`` of eq. (10) for
the vehicle the allocator flies, ``M``, ``J`` its mass and inertia (eq. 9). Without a
fault ``r = -[R^T f_d; tau_d]`` (the disturbance of eq. 9) plus model error. When input k
of module i is held at a value whatever is commanded, the modules miss
``B_FA (w(u_cmd) - w(u_act))``, which for a single input is one direction ``d_k`` times the
input error ``delta = u_cmd,k - u_act,k``:

* thrust of module i: eq. (2) scales all four entries of ``w_i`` with T, so
  ``d = B_i [1, kL alpha_x, kL alpha_y, kL' alpha_z]`` (per N; ``B_i`` the module's four
  columns of B_FA). A stopped fan is ``delta = T_cmd``: its thrust and its vane forces vanish;
* vane j of module i: ``d = B_FA[:, 4i + j] k_j T_i`` (per rad; ``k_j`` = kL or kL').

The residual and the commands go through the same first-order filter; a slow baseline
(a long first-order filter of the residual, frozen once a fault is declared) is taken
off, which removes a steady wind and slow model error. The residual and the directions
are whitened by the no-fault residual's standard deviations ``sigma`` (6,):
``z = r / sigma``, ``c_k = d_k / sigma``. For each hypothesis k::

    p_k = c_k . z / |c_k|   (sigma),     fit_k = p_k^2 / |z|^2

``p_k^2`` is the generalised likelihood ratio of a single-input fault of unknown size in
column k (twice its log); the largest is the best-fitting column.

Detection (persistence): a hypothesis counts when it explains at least ``min_fit`` of
the residual (a gust, not shaped like a column of B_FA, does not), and one CUSUM per
hypothesis accumulates its excess over ``threshold``,
``S_k = max(0, S_k + (|p_k| - threshold) dt)``; the alarm is raised when the largest S_k
exceeds ``persistence`` (sigma s): a large fault on its first sample, one just above the
threshold after ``persistence / (|p| - threshold)`` s, a short excursion not at all.

Isolation (direction): after the alarm, the fault is declared on the first sample at
which the best column beats every other by ``isolation_margin``:
``sqrt(p_best^2 - p_second^2) >= isolation_margin`` (the residual's distance to the
second-best column exceeds its distance to the best by that many sigma). Columns that
are parallel (planar3's three yaw vanes all make a pure yaw torque) are never isolated
from each other: :attr:`FaultDetector.alarm` is then raised with no fault declared.

Detectability: a held input shows only while its command differs from the held value
(a vane stuck where it is commanded is invisible, and harmless), and is isolated only if
its whitened column stands out by ``isolation_margin``. On planar3 with the noise of
config/scenarios/gusts.yaml the tangential vanes (vane_y: 0.7 N m of yaw per N) are
isolated from about 0.22 rad of error, the radial vanes (vane_x: a lateral force like a
gust's and 0.1 N m of pitch per N) are not detected within their range, and the yaw
vanes (parallel columns) are detected but not isolated; a stopped fan, thousands of
sigma, is detected and isolated on its first sample (bench/estimation.py).

The declared fault (:class:`ActuatorFault`) names the module and the input and estimates
the held value ``u_act = u_cmd - delta`` (N for a thrust, rad for a vane) by exponentially
weighted least squares over ``value_memory``, from the unfiltered residual (the filter's
rise would bias it just after a step): a stuck vane's angle, or a thrust near 0 for a
stopped fan. Once declared it is latched.

>>> import numpy as np
>>> from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring
>>> from modular_vtol_model.model.state import RigidBodyState
>>> triangle = ring(PROTOTYPE_MODULE, 3, 0.7)
>>> detector = FaultDetector(triangle)
>>> hover = np.tile([triangle.hover_thrust, 0.0, 0.0, 0.0], (3, 1))
>>> commands = hover.copy()
>>> commands[1, 2] = 0.3          # vane_y of module 1 commanded to 0.3 rad, but it stays at 0
>>> state = RigidBodyState()
>>> for k in range(40):           # the vehicle does not move: the hover wrench is all it makes
...     fault = detector.update(k * 0.005, state, hover if k < 20 else commands)
>>> fault.module, fault.actuator_name, round(fault.value, 2), detector.alarm_time, fault.time
(1, 'vane_y', 0.0, 0.11, 0.145)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from modular_vtol_allocator.allocation.allocator import Allocator
from modular_vtol_allocator.estimation.motion import FirstOrderFilter, MotionDifferencer, cross
from modular_vtol_model.analysis.failures import ACTUATOR_NAMES, INPUTS_PER_MODULE, Failure, FailureValue
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.module import module_wrench
from modular_vtol_model.model.state import RigidBodyState
from modular_vtol_model.model.validation import finite_array
from modular_vtol_model.model.vehicle import Vehicle

#: Below this whitened length (sigma per unit input) a hypothesis's direction carries no
#: information (a vane of a fan commanded to ~0 thrust): it is not tested. 1e-9 is far
#: below any real direction (a vane at hover is ~1e3 sigma per rad).
MIN_DIRECTION = 1e-9


class FaultKind(StrEnum):
    """What a declared fault is."""

    #: The thrust of a module is held near 0 (below ``stopped_fraction`` of T_hov).
    FAN_STOPPED = 'fan_stopped'
    #: An input (a thrust, or a vane) is held at another value.
    STUCK = 'stuck'


@dataclass(frozen=True)
class FaultDetectorOptions:
    """Settings of :class:`FaultDetector`.

    Attributes:
        force_std: standard deviation of the no-fault force residual per body axis (N),
            (3,): the disturbance force (gusts) and model error.
        torque_std: the same for the torque residual (N m), (3,).
        filter_time_constant: tau of the filter on the residual and the commands (s).
        baseline_time_constant: tau of the slow baseline taken off the residual (s).
        threshold: CUSUM reference (sigma): the smallest significance that accumulates.
        persistence: CUSUM decision level (sigma s).
        min_fit: share of the whitened residual a hypothesis must explain, in (0, 1].
        isolation_margin: sigma by which the best column must beat the second.
        stopped_fraction: a thrust held below this fraction of T_hov is a stopped fan.
        value_memory: forgetting time constant of the held-value estimate (s).
    """

    force_std: tuple[float, float, float] = (0.3, 0.3, 0.15)
    torque_std: tuple[float, float, float] = (0.02, 0.02, 0.01)
    filter_time_constant: float = 0.03
    baseline_time_constant: float = 2.0
    threshold: float = 6.0
    persistence: float = 0.05
    min_fit: float = 0.8
    isolation_margin: float = 4.0
    stopped_fraction: float = 0.1
    value_memory: float = 0.1

    def __post_init__(self) -> None:
        sigma = np.concatenate([np.asarray(self.force_std, float), np.asarray(self.torque_std, float)])
        if sigma.shape != (6,) or not (np.all(np.isfinite(sigma)) and np.all(sigma > 0)):
            raise ModelError('force_std and torque_std must be 3 finite numbers > 0 each')
        object.__setattr__(self, 'force_std', tuple(float(s) for s in sigma[:3]))
        object.__setattr__(self, 'torque_std', tuple(float(s) for s in sigma[3:]))
        if not (math.isfinite(self.filter_time_constant) and self.filter_time_constant >= 0):
            raise ModelError(f'filter_time_constant must be finite and >= 0, got {self.filter_time_constant!r}')
        positive = (
            'baseline_time_constant', 'threshold', 'persistence', 'isolation_margin', 'stopped_fraction',
            'value_memory',
        )  # fmt: skip
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ModelError(f'{name} must be finite and > 0, got {value!r}')
        if not 0 < self.min_fit <= 1:
            raise ModelError(f'min_fit must be in (0, 1], got {self.min_fit!r}')

    @property
    def sigma(self) -> NDArray[np.float64]:
        """``[force_std; torque_std]``, (6,)."""
        return np.array(self.force_std + self.torque_std)


@dataclass(frozen=True)
class ActuatorFault:
    """A declared fault: one input of one module held at a value.

    Attributes:
        module: module index.
        actuator: input index 0-3 (:data:`ACTUATOR_NAMES`: thrust, vane_x, vane_y, vane_z).
        kind: stopped fan or stuck input.
        value: estimated held value (N for a thrust, rad for a vane).
        time: when the fault was declared (s).
        alarm_time: when the alarm was raised (s), at or before :attr:`time`.
        significance: |p| of the hypothesis at the declaration (sigma).
    """

    module: int
    actuator: int
    kind: FaultKind
    value: float
    time: float
    alarm_time: float
    significance: float

    @property
    def actuator_name(self) -> str:
        """``thrust``, ``vane_x``, ``vane_y`` or ``vane_z``."""
        return ACTUATOR_NAMES[self.actuator]

    @property
    def label(self) -> str:
        """E.g. ``'module 2 fan stopped'``, ``'module 0 vane_y held at 0.200 rad'``."""
        if self.kind is FaultKind.FAN_STOPPED:
            return f'module {self.module} fan stopped'
        held = f'{self.value:.2f} N' if self.actuator == 0 else f'{self.value:.3f} rad'
        return f'module {self.module} {self.actuator_name} held at {held}'

    def as_failure(self) -> Failure:
        """The failure analysis' case (:mod:`modular_vtol_model.analysis.failures`): a stopped
        fan is the module's ``thrust_lost``; a stuck input its ``stuck_at_hover``, whose
        margins hold the input at its hover value (the held :attr:`value` is what
        :meth:`reconfigure` gives the allocator)."""
        if self.kind is FaultKind.FAN_STOPPED:
            return Failure(modules=(self.module,), value=FailureValue.THRUST_LOST)
        return Failure(actuator=(self.module, self.actuator), value=FailureValue.STUCK_AT_HOVER)

    def reconfigure(self, allocator: Allocator) -> None:
        """Tell the allocator: a stopped fan's module is failed with every input at 0
        (eq. 2: no thrust, no vane force); a stuck input is held at :attr:`value`."""
        if self.kind is FaultKind.FAN_STOPPED:
            allocator.set_failed_modules([self.module], np.zeros((1, INPUTS_PER_MODULE)))
        else:
            allocator.set_stuck_actuator(self.module, self.actuator, self.value)


class FaultDetector:
    """Residual-based detection and isolation of a single held input (module docstring).

    Call :meth:`update` once per odometry sample, at the controller rate.

    Args:
        vehicle: the vehicle the allocator flies (B_FA, M, J, the module's kL, kL').
        options: noise levels, filters, thresholds.
    """

    def __init__(self, vehicle: Vehicle, options: FaultDetectorOptions | None = None) -> None:
        self.vehicle = vehicle
        self.options = options or FaultDetectorOptions()
        o = self.options
        self._fa = np.array(vehicle.fa_matrix, dtype=np.float64)
        self._fa_blocks = self._fa.reshape(6, vehicle.n_modules, INPUTS_PER_MODULE)  # [row, module, input]
        self._mass = vehicle.total_mass
        self._inertia = np.array(vehicle.inertia, dtype=np.float64)
        self._sigma = o.sigma
        self._n = vehicle.n_modules
        m = vehicle.module
        self._lift = np.array([1.0, m.k_lift, m.k_lift, m.k_lift_yaw])
        self._stopped = o.stopped_fraction * vehicle.hover_thrust
        self._motion = MotionDifferencer(vehicle.gravity)
        self._residual_filter = FirstOrderFilter(o.filter_time_constant)
        self._command_filter = FirstOrderFilter(o.filter_time_constant)
        self._baseline = FirstOrderFilter(o.baseline_time_constant)
        self.reset()

    def reset(self) -> None:
        """No alarm, no fault, no history."""
        self._motion.reset()
        self._residual_filter.reset()
        self._command_filter.reset()
        self._baseline.reset()
        size = INPUTS_PER_MODULE * self._n
        #: CUSUM of each hypothesis (sigma s), (4N,), index 4 i + j.
        self.cusum = np.zeros(size)
        #: |p_k| of each hypothesis at the last sample (sigma), (4N,); 0 for those that
        #: explain less than ``min_fit`` of the residual.
        self.significance = np.zeros(size)
        #: When the alarm was raised (s), None before.
        self.alarm_time: float | None = None
        self._fault: ActuatorFault | None = None
        self._value_sums = (0.0, 0.0)

    @property
    def alarm(self) -> bool:
        """Whether a fault has been detected (isolated or not)."""
        return self.alarm_time is not None

    @property
    def fault(self) -> ActuatorFault | None:
        """The declared (isolated) fault, None before one."""
        return self._fault

    def update(self, time: float, state: RigidBodyState, commands: ArrayLike) -> ActuatorFault | None:
        """One odometry sample and the module commands sent with it.

        Args:
            time: sample time (s), increasing.
            state: odometry (world NED, body FRD) of the centre of mass.
            commands: (N, 4) module inputs ``[T (N), alpha_x, alpha_y, alpha_z (rad)]`` sent
                at this sample, held until the next.

        Returns:
            The declared fault (latched), None before one.

        Raises:
            ModelError: a non-finite number, wrong shape, or a time not after the
                previous one (the detector is unchanged).
        """
        held = finite_array(commands, (self._n, INPUTS_PER_MODULE), 'module commands')
        interval = self._motion.push(time, state, held.reshape(-1))
        if interval is None:
            return self._fault
        dt = interval.dt
        inputs = interval.inputs.reshape(self._n, INPUTS_PER_MODULE)
        commanded = self._fa @ module_wrench(self.vehicle.module, inputs).reshape(-1)
        w, w_dot = interval.angular_velocity, interval.angular_acceleration
        observed = np.concatenate(
            [self._mass * interval.specific_force, self._inertia @ w_dot + cross(w, self._inertia @ w)]
        )
        raw = commanded - observed
        residual = self._residual_filter.update(raw, dt)
        filtered_inputs = self._command_filter.update(interval.inputs, dt).reshape(self._n, INPUTS_PER_MODULE)
        if self._fault is not None:  # latched: the baseline frozen, the held value refined
            assert self._baseline.value is not None  # set on every sample before the declaration
            self._refine(dt, (raw - self._baseline.value) / self._sigma, inputs)
            return self._fault
        baseline = self._baseline.update(residual, dt)
        z = (residual - baseline) / self._sigma
        directions = self._directions(filtered_inputs) / self._sigma[:, None]  # c_k, (6, 4N)
        lengths = np.linalg.norm(directions, axis=0)
        usable = lengths > MIN_DIRECTION
        projection = np.where(usable, directions.T @ z / np.where(usable, lengths, 1.0), 0.0)  # p_k (sigma)
        energy = float(z @ z)
        fit = projection**2 / energy if energy > 0 else np.zeros_like(projection)
        o = self.options
        self.significance = np.where(fit >= o.min_fit, np.abs(projection), 0.0)
        self.cusum = np.maximum(0.0, self.cusum + (self.significance - o.threshold) * dt)
        if self.alarm_time is None and float(self.cusum.max()) > o.persistence:
            self.alarm_time = interval.time
        if self.alarm_time is not None:
            self._isolate(interval.time, dt, projection, fit, (raw - baseline) / self._sigma, inputs)
        return self._fault

    def _directions(self, inputs: NDArray[np.float64]) -> NDArray[np.float64]:
        """d_k of the module docstring at the commands ``inputs`` (N, 4), (6, 4N)."""
        per_newton = self._lift * inputs  # d w_i / d T (eq. 2): [1, kL alpha_x, kL alpha_y, kL' alpha_z]
        per_newton[:, 0] = self._lift[0]
        directions = self._fa_blocks * (self._lift * inputs[:, :1])  # vanes: column times k_j T_i
        directions[:, :, 0] = np.einsum('rnj,nj->rn', self._fa_blocks, per_newton)
        return directions.reshape(6, -1)

    def _isolate(
        self,
        time: float,
        dt: float,
        projection: NDArray[np.float64],
        fit: NDArray[np.float64],
        raw_z: NDArray[np.float64],
        inputs: NDArray[np.float64],
    ) -> None:
        """Declare the best column if it fits and beats the second by ``isolation_margin``."""
        o = self.options
        order = np.argsort(projection**2)
        best, second = int(order[-1]), int(order[-2])
        margin = math.sqrt(max(0.0, float(projection[best] ** 2 - projection[second] ** 2)))
        if fit[best] < o.min_fit or margin < o.isolation_margin:
            return
        module, actuator = divmod(best, INPUTS_PER_MODULE)
        assert self.alarm_time is not None
        self._fault = ActuatorFault(
            module=module, actuator=actuator, kind=FaultKind.STUCK, value=0.0, time=time,
            alarm_time=self.alarm_time, significance=float(abs(projection[best])),
        )  # fmt: skip
        self._value_sums = (0.0, 0.0)
        self._refine(dt, raw_z, inputs)

    def _refine(self, dt: float, z: NDArray[np.float64], inputs: NDArray[np.float64]) -> None:
        """Held value ``v`` of the declared input by least squares of ``z = c (u_cmd - v)``
        (unfiltered residual and commands), exponentially weighted over ``value_memory``."""
        fault = self._fault
        assert fault is not None
        column = INPUTS_PER_MODULE * fault.module + fault.actuator
        c = self._directions(inputs)[:, column] / self._sigma
        forget = math.exp(-dt / self.options.value_memory)
        numerator, denominator = self._value_sums
        weight = float(c @ c)
        numerator = forget * numerator + weight * float(inputs.reshape(-1)[column]) - float(c @ z)
        denominator = forget * denominator + weight
        self._value_sums = (numerator, denominator)
        value = numerator / denominator if denominator > 0 else float(inputs.reshape(-1)[column])
        stopped = fault.actuator == 0 and value <= self._stopped
        self._fault = ActuatorFault(
            module=fault.module, actuator=fault.actuator, kind=FaultKind.FAN_STOPPED if stopped else FaultKind.STUCK,
            value=value, time=fault.time, alarm_time=fault.alarm_time, significance=fault.significance,
        )  # fmt: skip


__all__ = ['ActuatorFault', 'FaultDetector', 'FaultDetectorOptions', 'FaultKind']

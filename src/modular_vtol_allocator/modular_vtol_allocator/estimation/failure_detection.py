"""Detection and isolation of a stopped fan or a stuck actuator from the wrench residual.

Residual, body FRD (N, N m), per odometry interval (:mod:`.motion`)::

    r = B_FA w(u) - [M b; J w_dot + w x J w],        b = R^T (dv/dt - g e3)

``u`` the inputs the actuators make of the commands, their mean over the interval
(:mod:`.actuators`: the box of eq. (4), the first-order thrust lag
``thrust_time_constant``, the vane rate limit ``vane_rate_limit``, the inputs the
formation holds at their value), ``w(u)`` the module wrenches of eq. (2) at that thrust,
``B_FA`` of eq. (10) for the vehicle the allocator flies, ``M``, ``J`` its mass and inertia
(eq. 9). Without a fault ``r = -[R^T f_d; tau_d]`` (the disturbance of eq. 9) plus model
error. Without the actuators' dynamics every fast command change (the recovery
manoeuvre after a failure: thrusts stepping by several N, vanes swinging across their
range) would leave a residual of tens to hundreds of sigma. When input k of module i is
held at a value whatever is commanded, the modules miss ``B_FA (w(u) - w(u_act))``, which
for a single input is one direction ``d_k`` times the input error ``delta = u_k - u_act,k``:

* thrust of module i: eq. (2) scales all four entries of ``w_i`` with T, so
  ``d = B_i [1, kL alpha_x, kL alpha_y, kL' alpha_z]`` (per N; ``B_i`` the module's four
  columns of B_FA). A stopped fan is ``delta = T``: its thrust and its vane forces vanish;
* vane j of module i: ``d = B_FA[:, 4i + j] k_j T_i`` (per rad; ``k_j`` = kL or kL').

The inputs the formation already holds (a failed module, a stuck vane) are not hypotheses.

The residual and the inputs go through the same first-order filter; a slow baseline
(a long first-order filter of the residual) is taken off, which removes a steady wind
and slow model error. Each sample is tested against the baseline as it was at the last
sample at which no hypothesis was accumulating (:attr:`FaultDetector.quiet_baseline`),
so a fault's first samples never leak into it, and it is frozen once a fault is declared.
After a (re)start the baseline is
the mean of the residual so far for ``learning_time``, the slow filter from then on.
The residual and the directions are whitened by the no-fault residual's standard
deviations ``sigma`` (6,): ``z = r / sigma``, ``c_k = d_k / sigma``.

Command timing: in a graph the commands act on the vehicle up to a few control periods
after the sample they are taken to act from (a free-running sim applies each from its
next step, message delays and a loaded machine add more). A command acting late leaves
in the residual what the actuators would have made of the commands on time minus what
they made of the late ones. The detector runs the actuators' prediction a second time,
``command_lag`` samples late, and once more with the commands given at the end of the
interval (lost samples in a graph leave intervals over which several commands acted,
the later ones unknown to the detector until the interval ends). It takes the residual's
covariance as ``I + Q`` with ``Q = l l^T + a a^T``, ``l`` and ``a`` the whitened
differences of the on-time predicted wrench from the late and from the ahead one, passed
through the residual's filter (:attr:`FaultDetector.doubt`): the residual is not trusted
along them, about as much as commands acting late or early could change it, while the
commands change and the actuators answer; in steady flight both are 0. The tests below
whiten by ``L^-1`` with ``L L^T = I + Q``, and the baseline weighs each sample by
``1 / (1 + tr Q)``, so a transient does not leak into it. Discounting a direction can
make a residual that fits no column (an unmodelled payload's weight and its offset's
torque) fit one once its large part is taken off: while Q is not 0 a hypothesis must
fit the residual both with and without the discount.

For each hypothesis k (``z``, ``c_k`` whitened by ``L^-1``)::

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
Nor is a column whose held-value estimate the input cannot hold (a vane beyond its stop,
a thrust beyond its range): the residual is then not that input's fault. Once the
formation holds a failure, a further fault must beat the second column by
``held_isolation_margin`` on every sample for ``held_confirmation_time``: the recovery
from the first, the commands at their limits, is when the residual is least reliable
(in a loaded graph the sim may run commands up to 170 ms late), and a held input persists.

Detectability: a held input shows only while its command differs from the held value
(a vane stuck where it is commanded is invisible, and harmless), and is isolated only if
its whitened column stands out by ``isolation_margin``. On planar3 with the noise of
config/scenarios/gusts.yaml the tangential vanes (vane_y: 0.7 N m of yaw per N) are
isolated from about 0.22 rad of error, the radial vanes (vane_x: a lateral force like a
gust's and 0.1 N m of pitch per N) are not detected within their range, and the yaw
vanes (parallel columns) are detected but not isolated; a stopped fan, thousands of
sigma, is detected and isolated on its first sample (bench/estimation.py).

The declared fault (:class:`ActuatorFault`) names the module and the input and estimates
the held value ``u_act = u - delta`` (N for a thrust, rad for a vane) by exponentially
weighted least squares over ``value_memory``, from the unfiltered residual (the filter's
rise would bias it just after a step): a stuck vane's angle, or a thrust near 0 for a
stopped fan. Once declared it is latched.

After a declaration the formation changes (the fault is held) and a detector for the
new formation takes over from the latched one (:meth:`FaultDetector.take_over`): the same
odometry, actuators, doubt and baseline (frozen at the alarm), so it watches from its
first sample; when the vehicle changed (a payload), the baseline starts from the residual
the new model leaves at the change.

>>> import numpy as np
>>> from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring
>>> from modular_vtol_model.model.state import RigidBodyState
>>> triangle = ring(PROTOTYPE_MODULE, 3, 0.7)
>>> detector = FaultDetector(triangle)
>>> hover = np.tile([triangle.hover_thrust, 0.0, 0.0, 0.0], (3, 1))
>>> commands = hover.copy()
>>> commands[1, 2] = 0.3          # vane_y of module 1 commanded to 0.3 rad, but it stays at 0
>>> state = RigidBodyState()
>>> for k in range(80):           # the vehicle does not move: the hover wrench is all it makes
...     fault = detector.update(k * 0.005, state, hover if k < 60 else commands)
>>> detector.learning, detector.alarm_time, round(fault.time, 3)
(False, 0.31, 0.345)
>>> fault.module, fault.actuator_name, abs(round(fault.value, 2))
(1, 'vane_y', 0.0)
"""

from __future__ import annotations

import collections
import copy
import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray

from modular_vtol_allocator.allocation.allocator import Allocator
from modular_vtol_allocator.estimation.actuators import ActuatorPrediction
from modular_vtol_allocator.estimation.motion import FirstOrderFilter, MotionDifferencer, MotionInterval, cross
from modular_vtol_model.analysis.failures import ACTUATOR_NAMES, INPUTS_PER_MODULE, Failure, FailureValue
from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.config import vehicle_to_mapping
from modular_vtol_model.model.module import module_wrench, stacked_gain
from modular_vtol_model.model.reconfiguration import FlightFormation, StuckActuator
from modular_vtol_model.model.state import RigidBodyState
from modular_vtol_model.model.validation import finite_array
from modular_vtol_model.model.vehicle import Vehicle

#: Below this whitened length (sigma per unit input) a hypothesis's direction carries no
#: information (a vane of a fan commanded to ~0 thrust): it is not tested. 1e-9 is far
#: below any real direction (a vane at hover is ~1e3 sigma per rad).
MIN_DIRECTION = 1e-9

#: Share of an input's range (T_bar for a thrust, alpha_bar for a vane) by which a
#: declared fault's held-value estimate may lie outside what the input can make: the
#: estimate from the declaring sample alone is within a few per cent (bench/estimation.py);
#: a quarter leaves room for a vane stuck at its stop, and none for a vane at 0.65 rad.
HELD_VALUE_SLACK = 0.25

#: Below this trace (sigma^2) the doubt Q of late commands is dropped: a
#: hundred-thousandth of the noise variance changes no test.
NEGLIGIBLE_DOUBT = 1e-5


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
        held_isolation_margin: the same once the formation holds a failure (sigma): in the
            recovery that follows one, with the commands at their limits, a second fault
            must stand out further.
        held_confirmation_time: and must stay isolated, the same column on every sample,
            for this long (s), >= 0: a recovery transient does not.
        stopped_fraction: a thrust held below this fraction of T_hov is a stopped fan.
        value_memory: forgetting time constant of the held-value estimate (s).
        thrust_time_constant: tau of the actuators' first-order thrust lag (s), >= 0; 0 = none
            (:mod:`.actuators`).
        vane_rate_limit: the vanes' largest speed (rad/s), > 0; ``inf`` = none.
        command_lag: how many samples after the one they are given with the commands may
            act (samples, >= 0): the command timing of the module docstring; 0 = exactly.
        learning_time: after a (re)start the baseline is the mean of the residual over this
            long, then the slow filter (s), >= 0.
    """

    force_std: tuple[float, float, float] = (0.3, 0.3, 0.15)
    torque_std: tuple[float, float, float] = (0.02, 0.02, 0.01)
    filter_time_constant: float = 0.03
    baseline_time_constant: float = 2.0
    threshold: float = 6.0
    persistence: float = 0.05
    min_fit: float = 0.8
    isolation_margin: float = 4.0
    held_isolation_margin: float = 4.0
    held_confirmation_time: float = 0.0
    stopped_fraction: float = 0.1
    value_memory: float = 0.1
    thrust_time_constant: float = 0.0
    vane_rate_limit: float = math.inf
    command_lag: int = 0
    learning_time: float = 0.25

    def __post_init__(self) -> None:
        sigma = np.concatenate([np.asarray(self.force_std, float), np.asarray(self.torque_std, float)])
        if sigma.shape != (6,) or not (np.all(np.isfinite(sigma)) and np.all(sigma > 0)):
            raise ModelError('force_std and torque_std must be 3 finite numbers > 0 each')
        object.__setattr__(self, 'force_std', tuple(float(s) for s in sigma[:3]))
        object.__setattr__(self, 'torque_std', tuple(float(s) for s in sigma[3:]))
        if isinstance(self.command_lag, bool) or not isinstance(self.command_lag, int) or self.command_lag < 0:
            raise ModelError(f'command_lag must be an integer >= 0, got {self.command_lag!r}')
        for name in ('filter_time_constant', 'thrust_time_constant', 'learning_time', 'held_confirmation_time'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ModelError(f'{name} must be finite and >= 0, got {value!r}')
        if not self.vane_rate_limit > 0:
            raise ModelError(f'vane_rate_limit must be > 0 (inf: none), got {self.vane_rate_limit!r}')
        positive = (
            'baseline_time_constant', 'threshold', 'persistence', 'isolation_margin', 'held_isolation_margin',
            'stopped_fraction', 'value_memory',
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
        margin: by how much it beat the runner-up, ``sqrt(p^2 - p_2^2)`` (sigma).
        runner_up: the second-best hypothesis, input ``4 i + j``.
    """

    module: int
    actuator: int
    kind: FaultKind
    value: float
    time: float
    alarm_time: float
    significance: float
    margin: float
    runner_up: int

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


def hypothesis_fit(
    z: NDArray[np.float64], directions: NDArray[np.float64], usable: NDArray[np.bool_]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``p_k`` and ``fit_k`` of the module docstring, each (4N,), for the whitened residual
    ``z`` (6,) and directions ``c_k`` (6, 4N); 0 for the hypotheses not ``usable`` (4N,)."""
    lengths = np.linalg.norm(directions, axis=0)
    projection = np.where(usable, directions.T @ z / np.where(usable, lengths, 1.0), 0.0)
    energy = float(z @ z)
    fit = projection**2 / energy if energy > 0 else np.zeros_like(projection)
    return projection, fit


def held_inputs(formation: FlightFormation) -> dict[int, float]:
    """The inputs ``formation`` holds, entry ``4 i + j`` -> value (N or rad): a failed
    module's four at 0 (``thrust_lost``: no thrust, so its vanes make nothing, eq. 2) and
    each stuck actuator at its value."""
    vehicle = formation.vehicle
    held = Failure(modules=formation.failed_modules, value=FailureValue.THRUST_LOST).fixed_inputs(vehicle)
    for stuck in formation.stuck:
        held.setdefault(INPUTS_PER_MODULE * stuck.module + stuck.actuator, float(stuck.value))
    return held


def held_in(formation: FlightFormation, fault: ActuatorFault) -> bool:
    """Whether ``formation`` already holds ``fault``: its module failed, or (a stuck
    input) that input stuck."""
    if fault.module in formation.failed_modules:
        return True
    return fault.kind is FaultKind.STUCK and any(
        (s.module, s.actuator) == (fault.module, fault.actuator) for s in formation.stuck
    )


def with_fault(formation: FlightFormation, fault: ActuatorFault) -> FlightFormation:
    """``formation`` with ``fault``: the module failed for a stopped fan; for a stuck
    input, that input stuck at the estimated value (a vane's clipped to its limit; a
    stuck thrust is above ``stopped_fraction`` of T_hov, or it would be a stopped fan)."""
    if fault.kind is FaultKind.FAN_STOPPED:
        return dataclasses.replace(formation, failed_modules=tuple(sorted({*formation.failed_modules, fault.module})))
    value = fault.value
    if fault.actuator > 0:
        limit = formation.vehicle.module.vane_limit
        value = min(max(value, -limit), limit)
    stuck = (*formation.stuck, StuckActuator(fault.module, fault.actuator, value))
    return dataclasses.replace(formation, stuck=tuple(sorted(stuck, key=lambda s: (s.module, s.actuator))))


class FaultDetector:
    """Residual-based detection and isolation of a single held input (module docstring).

    Call :meth:`update` once per odometry sample, at the controller rate.

    Args:
        vehicle: the vehicle the allocator flies (B_FA, M, J, the module's kL, kL', the box).
        options: noise levels, filters, thresholds, the actuators and the command timing.
        held: inputs known to be held, entry ``4 i + j`` -> value (N or rad) (:func:`held_inputs`
            of the formation flown): the actuators make that value whatever is commanded,
            and they are not hypotheses.
    """

    def __init__(
        self, vehicle: Vehicle, options: FaultDetectorOptions | None = None, held: Mapping[int, float] | None = None
    ) -> None:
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
        self._gain = stacked_gain(m, vehicle.hover_thrust, self._n)
        self._stopped = o.stopped_fraction * vehicle.hover_thrust
        self._actuators = ActuatorPrediction(vehicle, o.thrust_time_constant, o.vane_rate_limit, held)
        self._late_actuators = ActuatorPrediction(vehicle, o.thrust_time_constant, o.vane_rate_limit, held)
        #: Whether each input (4N,) is a hypothesis: every one but the held.
        self.tested = np.ones(INPUTS_PER_MODULE * self._n, dtype=bool)
        self.tested[list(self._actuators.held)] = False
        self._motion = MotionDifferencer(vehicle.gravity)
        self._residual_filter = FirstOrderFilter(o.filter_time_constant)
        self._lateness_filter = FirstOrderFilter(o.filter_time_constant)
        self._earliness_filter = FirstOrderFilter(o.filter_time_constant)
        self._input_filter = FirstOrderFilter(o.filter_time_constant)
        self._baseline = FirstOrderFilter(o.baseline_time_constant)
        self.reset()

    @classmethod
    def for_formation(cls, formation: FlightFormation, options: FaultDetectorOptions | None = None) -> FaultDetector:
        """The detector of ``formation``: its vehicle, its failed modules and stuck actuators held."""
        return cls(formation.vehicle, options, held_inputs(formation))

    def reset(self) -> None:
        """No alarm, no fault, no history: the baseline is learnt again."""
        self._motion.reset()
        self._actuators.reset()
        self._late_actuators.reset()
        filters = (self._residual_filter, self._lateness_filter, self._earliness_filter, self._input_filter)
        for signal in (*filters, self._baseline):
            signal.reset()
        size = INPUTS_PER_MODULE * self._n
        #: CUSUM of each hypothesis (sigma s), (4N,), index 4 i + j.
        self.cusum = np.zeros(size)
        #: |p_k| of each hypothesis at the last sample (sigma), (4N,); 0 for those that
        #: explain less than ``min_fit`` of the residual.
        self.significance = np.zeros(size)
        #: When the alarm was raised (s), None before.
        self.alarm_time: float | None = None
        #: Time the baseline has been learnt over since the (re)start (s).
        self.learnt = 0.0
        #: Q of the module docstring: the residual's doubt along what late commands change, (6, 6).
        self.doubt = np.zeros((6, 6))
        self._given: collections.deque[NDArray[np.float64]] = collections.deque(maxlen=self.options.command_lag + 1)
        self._learnt_weight = 0.0
        #: The baseline each sample is tested against (6,), N and N m: the tracked baseline
        #: as of the last sample at which every CUSUM was 0, so it holds neither the sample
        #: tested nor any since a hypothesis began to accumulate (a fault's first samples);
        #: frozen from the declaration. None before the first sample.
        self.quiet_baseline: NDArray[np.float64] | None = None
        #: The detector of another vehicle this one took over from, and the level its baseline moves from.
        self._recentre: tuple[FaultDetector, NDArray[np.float64]] | None = None
        self._fault: ActuatorFault | None = None
        self._value_sums = (0.0, 0.0)
        self._candidate: tuple[int, float] | None = None  # (hypothesis, since when it is isolated)

    def take_over(self, previous: FaultDetector) -> None:
        """Go on from where ``previous``, the detector of the formation before this one
        (the same modules), stopped: its last odometry sample, the actuators' state (with
        this detector's held inputs, on time and late), the recent commands and the
        residual's baseline, so that no sample is lost, a transient under way is still
        predicted and nothing is learnt again. With the same vehicle (the new formation
        only holds more inputs: a declared fault) the baseline is ``previous``'s, frozen
        at its alarm. With another vehicle (a payload) the model error changed: on the
        first interval the baseline is set to ``previous``'s filtered residual (its
        frozen baseline if it raised an alarm) moved by the change of model, i.e. the
        residual this vehicle's model leaves now, and tracked slowly from there."""
        if previous.vehicle.n_modules != self._n:
            raise ModelError(f'cannot take over a detector of {previous.vehicle.n_modules} modules with {self._n}')
        self.reset()
        self._motion = copy.copy(previous._motion)
        self._actuators.take_over(previous._actuators)
        self._late_actuators.take_over(previous._late_actuators)
        self._given.extend(previous._given)
        for mine, theirs in (
            (self._lateness_filter, previous._lateness_filter),
            (self._earliness_filter, previous._earliness_filter),
        ):
            mine.value = None if theirs.value is None else theirs.value.copy()
        self.doubt = previous.doubt.copy()
        self.learnt, self._learnt_weight = previous.learnt, previous._learnt_weight
        if previous._recentre is not None:  # it saw no interval since its own take-over: its level still waits
            self._recentre = previous._recentre
            return
        if previous.quiet_baseline is None:
            return
        if vehicle_to_mapping(previous.vehicle) == vehicle_to_mapping(self.vehicle):
            self.quiet_baseline = previous.quiet_baseline.copy()
            self._baseline.value = previous.quiet_baseline.copy()
        else:  # its filtered residual (its frozen baseline after an alarm or before any interval)
            filtered = previous._residual_filter.value
            level = previous.quiet_baseline if previous.alarm or filtered is None else filtered
            self._recentre = (previous, level.copy())

    def allocated_wrench(self, commands: NDArray[np.float64]) -> NDArray[np.float64]:
        """``B_FA K(T_hov) u`` (6,), body FRD, of ``commands`` (N, 4): the wrench the allocator
        reports as achieved for them (eqs. 3, 10), by which their stamp is found
        (:mod:`.command_pairing`)."""
        return self._fa @ (self._gain * commands.reshape(-1))

    @property
    def alarm(self) -> bool:
        """Whether a fault has been detected (isolated or not)."""
        return self.alarm_time is not None

    @property
    def learning(self) -> bool:
        """Whether the baseline is still the mean of the residual since the (re)start."""
        return self.learnt < self.options.learning_time

    @property
    def fault(self) -> ActuatorFault | None:
        """The declared (isolated) fault, None before one."""
        return self._fault

    def update(self, time: float, state: RigidBodyState, commands: ArrayLike) -> ActuatorFault | None:
        """One odometry sample and the module commands in force from it.

        Args:
            time: sample time (s), increasing.
            state: odometry (world NED, body FRD) of the centre of mass.
            commands: (N, 4) module inputs ``[T (N), alpha_x, alpha_y, alpha_z (rad)]`` in
                force from this sample until the next (or up to ``command_lag`` samples late).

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
        commanded = interval.inputs.reshape(self._n, INPUTS_PER_MODULE)
        ahead = self._actuators.interval(held, dt)[0] if self.options.command_lag else None  # the next commands'
        made = self._actuators.advance(commanded, dt)  # the mean inputs over the interval
        raw = self._residual(made, interval)
        if self._recentre is not None:
            previous, level = self._recentre
            self._recentre_baseline(level + raw - previous._residual(made, interval))
        self._doubt_timing(commanded, made, ahead, dt)
        residual = self._residual_filter.update(raw, dt)
        filtered_inputs = self._input_filter.update(made.reshape(-1), dt).reshape(self._n, INPUTS_PER_MODULE)
        baseline = residual if self.quiet_baseline is None else self.quiet_baseline
        if self._fault is not None:  # latched: the baseline frozen, the held value refined
            self._refine(dt, (raw - baseline) / self._sigma, made)
            return self._fault
        certainty = 1.0 / (1.0 + float(np.trace(self.doubt)))  # the sample's weight in the baseline
        tracked = (
            self._learn(residual, dt, certainty) if self.learning else self._baseline.update(residual, dt, certainty)
        )
        o = self.options
        plain_z = (residual - baseline) / self._sigma
        plain_directions = self._directions(filtered_inputs) / self._sigma[:, None]  # c_k, (6, 4N)
        usable = self.tested & (np.linalg.norm(plain_directions, axis=0) > MIN_DIRECTION)
        whiten = self._whitening()
        projection, fit = hypothesis_fit(whiten(plain_z), whiten(plain_directions), usable)
        if self.doubt.any():  # the fit of the residual as seen too (module docstring)
            fit = np.minimum(fit, hypothesis_fit(plain_z, plain_directions, usable)[1])
        self.significance = np.where(fit >= o.min_fit, np.abs(projection), 0.0)
        self.cusum = np.maximum(0.0, self.cusum + (self.significance - o.threshold) * dt)
        if not self.cusum.any():  # quiet: this sample may join the baseline of the next
            self.quiet_baseline = tracked
            self.alarm_time, self._candidate = None, None  # an undeclared alarm whose evidence is all gone is over
        if self.alarm_time is None and float(self.cusum.max()) > o.persistence:
            self.alarm_time = interval.time
        if self.alarm_time is not None:
            self._isolate(interval.time, dt, projection, fit, (raw - baseline) / self._sigma, made)
        return self._fault

    def _recentre_baseline(self, baseline: NDArray[np.float64]) -> None:
        """:meth:`take_over` from another vehicle, at the first interval: ``baseline`` (6,)
        is the level the previous detector had plus what this model leaves of the residual
        more than the previous one's on that interval."""
        self.quiet_baseline = baseline
        self._baseline.value = baseline.copy()
        self._recentre = None

    def _residual(self, inputs: NDArray[np.float64], interval: MotionInterval) -> NDArray[np.float64]:
        """``r`` of the module docstring (6,) for the mean ``inputs`` (N, 4) over ``interval``."""
        predicted = self._fa @ module_wrench(self.vehicle.module, inputs).reshape(-1)
        w, w_dot = interval.angular_velocity, interval.angular_acceleration
        observed = np.concatenate(
            [self._mass * interval.specific_force, self._inertia @ w_dot + cross(w, self._inertia @ w)]
        )
        return predicted - observed

    def _doubt_timing(
        self, commanded: NDArray[np.float64], made: NDArray[np.float64], ahead: NDArray[np.float64] | None, dt: float
    ) -> None:
        """Q of the module docstring, ``l l^T + a a^T``: ``l`` the filtered, whitened
        difference between the wrench of the inputs ``made`` (N, 4) of the commands on time
        and of those given ``command_lag`` samples before them, ``a`` the same with the
        inputs ``ahead`` (N, 4) the next commands would have made over the interval."""
        self._given.append(commanded)
        if ahead is None:
            return
        late = self._late_actuators.advance(self._given[0], dt)
        wrench = self._fa @ module_wrench(self.vehicle.module, made).reshape(-1)
        lateness = self._lateness_filter.update(
            (wrench - self._fa @ module_wrench(self.vehicle.module, late).reshape(-1)) / self._sigma, dt
        )
        earliness = self._earliness_filter.update(
            (wrench - self._fa @ module_wrench(self.vehicle.module, ahead).reshape(-1)) / self._sigma, dt
        )
        self.doubt = np.outer(lateness, lateness) + np.outer(earliness, earliness)
        if float(np.trace(self.doubt)) < NEGLIGIBLE_DOUBT:
            self.doubt[:] = 0.0

    def _whitening(self) -> Callable[[NDArray[np.float64]], NDArray[np.float64]]:
        """``x -> L^-1 x`` with ``L L^T = I + Q`` (identity while Q is 0), for (6,) or (6, K)."""
        if not self.doubt.any():
            return lambda x: x
        inverse = np.linalg.inv(np.linalg.cholesky(np.eye(6) + self.doubt))  # 6 x 6: a few microseconds
        return lambda x: inverse @ x

    def _learn(self, residual: NDArray[np.float64], dt: float, weight: float) -> NDArray[np.float64]:
        """The baseline while learning (returned, a copy): the mean of the residual since
        the (re)start, each sample weighted by ``weight`` (its certainty); learning ends
        after ``learning_time``."""
        self.learnt += dt
        self._learnt_weight += weight * dt
        if self._baseline.value is None:
            self._baseline.value = residual.copy()
        elif self._learnt_weight > 0.0:
            self._baseline.value += (weight * dt / self._learnt_weight) * (residual - self._baseline.value)
        return self._baseline.value.copy()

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
        """Declare the best column if it fits, beats the second by the isolation margin and
        its held value is one the input can hold (:meth:`_can_hold`); once the formation
        holds a failure, by ``held_isolation_margin`` and on every sample over
        ``held_confirmation_time``."""
        o = self.options
        order = np.argsort(projection**2)
        best, second = int(order[-1]), int(order[-2])
        margin = math.sqrt(max(0.0, float(projection[best] ** 2 - projection[second] ** 2)))
        held = bool(self._actuators.held)
        if fit[best] < o.min_fit or margin < (o.held_isolation_margin if held else o.isolation_margin):
            self._candidate = None
            return
        if held:  # a further fault: the same column isolated without a break for held_confirmation_time
            if self._candidate is None or self._candidate[0] != best:
                self._candidate = (best, time)
            if time - self._candidate[1] < o.held_confirmation_time:
                return
        module, actuator = divmod(best, INPUTS_PER_MODULE)
        assert self.alarm_time is not None
        self._fault = ActuatorFault(
            module=module, actuator=actuator, kind=FaultKind.STUCK, value=0.0, time=time,
            alarm_time=self.alarm_time, significance=float(abs(projection[best])), margin=margin, runner_up=second,
        )  # fmt: skip
        self._value_sums = (0.0, 0.0)
        self._refine(dt, raw_z, inputs)
        if not self._can_hold(self._fault):
            self._fault = None  # not that input's fault: keep testing (the alarm stands)

    def _can_hold(self, fault: ActuatorFault) -> bool:
        """Whether ``fault``'s held value is within what its input can make, widened by
        :data:`HELD_VALUE_SLACK` of its range (the first samples' estimate is coarse): a
        thrust in ``[0, T_hov + T_bar]``, a vane within ``alpha_bar``. A value beyond
        means the residual, though along the column, is not that input held."""
        module = self.vehicle.module
        if fault.actuator == 0:
            slack = HELD_VALUE_SLACK * module.thrust_range
            return -slack <= fault.value <= self.vehicle.hover_thrust + module.thrust_range + slack
        return abs(fault.value) <= (1.0 + HELD_VALUE_SLACK) * module.vane_limit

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
        kind = FaultKind.FAN_STOPPED if stopped else FaultKind.STUCK
        self._fault = dataclasses.replace(fault, kind=kind, value=value)


__all__ = [
    'ActuatorFault',
    'FaultDetector',
    'FaultDetectorOptions',
    'FaultKind',
    'held_in',
    'held_inputs',
    'with_fault',
]

"""Hover/pose controller core (pure): state and pose setpoint -> desired body wrench for the allocator.

Everything is in the paper's frames: position and velocity world NED, R body FRD ->
world NED, omega and the output wrench body FRD. The plant is eq. (9):
``M v_dot = M g e3 + R f_c + f_d``, ``J w_dot = -w x J w + tau_c + tau_d``.

Position loop (both modes), mass-normalised PID with the gravity feed-forward::

    a_cmd   = -kp (p - p*) - kd v - ki integral(p - p*)       world NED (m/s^2)
    F_world = M (a_cmd - g e3)                                 the R f_c that gives a_cmd

Modes (string enum, from the ranks of B_FA and B_VT, conditions (12)-(13)):

* ``fa`` (rank B_FA = 6): position and attitude are independent. ``f_c = R^T F_world``
  and the attitude tracks the setpoint's (level, with its yaw) whatever the lateral force:
  a lateral push is rejected with the vanes, attitude held level (Section V).
* ``vt`` (rank B_VT = 4): force only along body z. The desired body z axis is
  ``-F_world / |F_world|`` (tilt limited to ``max_tilt``), completed with the setpoint's
  yaw into ``R_d``; ``f_z = F_world . R e3`` and ``f_x = f_y = 0``: the vehicle tilts to
  make lateral force.

Attitude loop: PD on SO(3) (Lee, Leok and McClamroch), ``e_R = 1/2 vee(R_d^T R - R^T R_d)``,
``tau_c = J (-kR e_R - kw omega) + omega x J omega``.

Anti-windup: the integral is frozen while the allocator reports ``saturated`` (the
wrench asked for was not achieved) and each axis of ``ki * integral`` is bounded by
``integral_limit``.

One step of these laws is one numba kernel, :func:`pose_control` (explicit signature,
compiled on import and cached beside the module), which :meth:`PoseController.update`
(the node) and :meth:`PoseController.update_state` (the headless loop) both run;
:func:`thrust_attitude` and :func:`attitude_error` are its parts.

Call sequence (the node and the headless loop)::

    gains = load_controller_gains('config/params/controller.yaml')
    ctrl = PoseController(vehicle, select_mode(vehicle, gains.mode), gains)
    setpoint = PoseSetpoint.level([0, 0, -1], yaw=0.0)
    wrench = ctrl.update(p, v, R, omega, setpoint, dt=1 / gains.rate, saturated=last.status == 'saturated')
    result = allocator.allocate(wrench)

>>> import numpy as np
>>> from modular_vtol_model.model.module import ModuleParams
>>> from modular_vtol_model.model.vehicle import Vehicle
>>> m = ModuleParams(mass=1.5, thrust_range=1.2, vane_limit=0.4, k_lift=0.204, k_lift_yaw=0.082)
>>> v = Vehicle.from_formation(m, psi=[0, -2 * np.pi / 3, 2 * np.pi / 3], r=[0.7] * 3, h=[0.0] * 3)
>>> ctrl = PoseController(v, ControlMode.FULLY_ACTUATED, DEFAULT_GAINS)
>>> w = ctrl.update(np.zeros(3), np.zeros(3), np.eye(3), np.zeros(3), PoseSetpoint.level([0, 0, 0]), 0.005)
>>> np.round(w, 4).tolist()        # hover: f_c = -M g e3, no torque
[0.0, 0.0, -44.1299, 0.0, 0.0, 0.0]
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from modular_vtol_allocator import vector3
from modular_vtol_allocator.allocation.kernels import ALLOCATION_FREE, entry_point
from modular_vtol_allocator.vector3 import Matrix, Vector
from modular_vtol_model.errors import ConfigError, ModelError
from modular_vtol_model.model.vehicle import Vehicle
from modular_vtol_model.model.yaml_fields import mapping, number, read_yaml_file

#: Node name under which config/params/controller.yaml keeps the gains.
NODE_NAME = 'controller_node'
#: ROS 2 parameter-file key between the node name and the parameters.
ROS_PARAMETERS = 'ros__parameters'
#: Keys of a parameter file that address the controller: its name, and the ROS 2
#: wildcards that match it under any namespace (``/**``, which the shipped file uses).
ANY_NODE = '/**'
NODE_KEYS = (NODE_NAME, ANY_NODE, f'{ANY_NODE}/{NODE_NAME}')

#: Below this |F_world| (N) the desired thrust direction is undefined (free fall is
#: asked for): the vt mode then keeps the body z axis vertical. 1e-9 N is far below
#: any force a module makes.
MIN_THRUST_DIRECTION = 1e-9


class ControlMode(enum.StrEnum):
    """Which allocation problem the controller feeds (Section III)."""

    FULLY_ACTUATED = 'fa'  # FA-CAP, needs rank B_FA = 6 (12)
    VECTORED_THRUST = 'vt'  # VT-CAP, needs rank B_VT = 4 (13)


#: ``mode`` parameter value meaning "fa if rank B_FA = 6, else vt".
AUTO_MODE = 'auto'


def select_mode(vehicle: Vehicle, requested: str = AUTO_MODE) -> ControlMode:
    """The control mode for ``vehicle``: ``requested`` if it is achievable, or by rank when 'auto'.

    Raises:
        ModelError: the mode is unknown, or the vehicle satisfies neither (12) nor (13)
            (or not the one requested).
    """
    rank_fa, rank_vt = vehicle.ranks()
    if requested == AUTO_MODE:
        if rank_fa == 6:
            return ControlMode.FULLY_ACTUATED
        if rank_vt == 4:
            return ControlMode.VECTORED_THRUST
        raise ModelError(f'{vehicle.name}: rank B_FA = {rank_fa}, rank B_VT = {rank_vt}: neither (12) nor (13) holds')
    try:
        mode = ControlMode(requested)
    except ValueError:
        raise ModelError(f'unknown control mode {requested!r} (known: auto, fa, vt)') from None
    if mode is ControlMode.FULLY_ACTUATED and rank_fa < 6:
        raise ModelError(f'{vehicle.name}: mode fa needs rank B_FA = 6 (12), it is {rank_fa}')
    if mode is ControlMode.VECTORED_THRUST and rank_vt < 4:
        raise ModelError(f'{vehicle.name}: mode vt needs rank B_VT = 4 (13), it is {rank_vt}')
    return mode


def _triple(value: float) -> NDArray[np.float64]:
    return np.full(3, float(value))


@dataclass(frozen=True, eq=False)
class ControllerGains:
    """Gains of :class:`PoseController`, mass- and inertia-normalised so they suit any vehicle.

    Attributes:
        rate: controller rate (Hz); the headless loop and the node run it at this rate.
        mode: ``auto``, ``fa`` or ``vt``.
        position_kp: (3,) world NED axes (1/s^2).
        position_ki: (3,) (1/s^3).
        position_kd: (3,) (1/s).
        integral_limit: (3,) bound on each axis of ``ki * integral`` (m/s^2).
        attitude_kp: (3,) body FRD axes (1/s^2).
        attitude_kd: (3,) (1/s).
        max_tilt: largest tilt the vt mode commands (rad), in (0, pi/2).
    """

    rate: float = 200.0
    mode: str = AUTO_MODE
    position_kp: NDArray[np.float64] = field(default_factory=lambda: _triple(2.0))
    position_ki: NDArray[np.float64] = field(default_factory=lambda: _triple(0.8))
    position_kd: NDArray[np.float64] = field(default_factory=lambda: _triple(3.0))
    integral_limit: NDArray[np.float64] = field(default_factory=lambda: _triple(1.0))
    attitude_kp: NDArray[np.float64] = field(default_factory=lambda: _triple(25.0))
    attitude_kd: NDArray[np.float64] = field(default_factory=lambda: _triple(10.0))
    max_tilt: float = 0.35


#: The gains of config/params/controller.yaml (a test keeps the two equal), used when
#: no parameter file is given.
DEFAULT_GAINS = ControllerGains()

#: Parameter name (dotted, as ROS flattens nested keys) -> ControllerGains field.
_PARAMETERS = {
    'rate': 'rate',
    'mode': 'mode',
    'position.kp': 'position_kp',
    'position.ki': 'position_ki',
    'position.kd': 'position_kd',
    'position.integral_limit': 'integral_limit',
    'attitude.kp': 'attitude_kp',
    'attitude.kd': 'attitude_kd',
    'max_tilt': 'max_tilt',
}
_VECTOR_FIELDS = {'position_kp', 'position_ki', 'position_kd', 'integral_limit', 'attitude_kp', 'attitude_kd'}


def flatten_parameters(data: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Nested parameters as rclpy names them: ``{'position': {'kp': x}}`` -> ``{'position.kp': x}``."""
    flat: dict[str, Any] = {}
    for key, value in data.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(flatten_parameters(value, f'{name}.'))
        else:
            flat[name] = value
    return flat


def gains_from_parameters(data: Mapping[str, Any], source: str = '<parameters>') -> ControllerGains:
    """Gains from a parameter mapping, missing ones at their defaults.

    Accepts the whole parameter file (``{/**: {ros__parameters: {...}}}``, or the node's
    name instead of ``/**``),
    the ``ros__parameters`` mapping itself, nested (``position: {kp: [...]}``) or with
    dotted names (``position.kp``) as ``rclpy`` returns them. A vector gain may be one
    number (all axes) or three.

    Raises:
        ConfigError: unknown parameter, wrong type, non-finite, negative, or
            out-of-range value.
    """
    data = mapping(data, source, '<root>')
    node_key = next((key for key in NODE_KEYS if key in data), None)
    if node_key is not None:
        node = data[node_key]
        if not isinstance(node, Mapping) or ROS_PARAMETERS not in node:
            raise ConfigError(source, node_key, f'must hold a {ROS_PARAMETERS} mapping')
        data = node[ROS_PARAMETERS]
    elif ROS_PARAMETERS in data:
        data = data[ROS_PARAMETERS]
    data = mapping(data, source, ROS_PARAMETERS)
    values: dict[str, Any] = {}
    for name, value in flatten_parameters(data).items():
        if name == 'use_sim_time':  # a standard ROS parameter, not a gain
            continue
        if name not in _PARAMETERS:
            raise ConfigError(source, name, f"unknown parameter (known: {', '.join(sorted(_PARAMETERS))})")
        attr = _PARAMETERS[name]
        if attr == 'mode':
            if value not in (AUTO_MODE, *(m.value for m in ControlMode)):
                raise ConfigError(source, name, f'must be auto, fa or vt, got {value!r}')
            values[attr] = value
        elif attr in _VECTOR_FIELDS:
            values[attr] = _gain_vector(value, source, name)
        else:
            values[attr] = number(value, source, name, positive=True)
    if 'max_tilt' in values and not values['max_tilt'] < math.pi / 2:
        raise ConfigError(source, 'max_tilt', f"must be below pi/2 rad, got {values['max_tilt']:g}")
    return ControllerGains(**values)


def gains_to_parameters(gains: ControllerGains) -> dict[str, Any]:
    """The parameter-file form ``{/**: {ros__parameters: {...}}}`` of ``gains`` (the
    shipped file's, which applies to the controller under any name and namespace)."""
    params: dict[str, Any] = {}
    for name, attr in _PARAMETERS.items():
        value = getattr(gains, attr)
        value = value.tolist() if isinstance(value, np.ndarray) else value
        node = params
        *parents, leaf = name.split('.')
        for parent in parents:
            node = node.setdefault(parent, {})
        node[leaf] = value
    return {ANY_NODE: {ROS_PARAMETERS: params}}


def load_controller_gains(path: str | Path) -> ControllerGains:
    """Read gains from a ROS 2 parameter file such as config/params/controller.yaml.

    Raises:
        ConfigError: missing or unreadable file, bad YAML or a bad parameter.
    """
    data = read_yaml_file(path)
    return gains_from_parameters(data, str(path))


def _gain_vector(value: Any, source: str, name: str) -> NDArray[np.float64]:
    if isinstance(value, (list, tuple)):
        if len(value) != 3:
            raise ConfigError(source, name, f'must be one number or 3, got {len(value)}')
        return np.array([number(v, source, f'{name}[{k}]', non_negative=True) for k, v in enumerate(value)])
    return _triple(number(value, source, name, non_negative=True))


@dataclass(frozen=True, eq=False)
class PoseSetpoint:
    """A pose to hold.

    Attributes:
        position: p*, (3,) world NED (m).
        rotation: R*, (3, 3) body FRD -> world NED. The vt mode uses only its yaw.
    """

    position: NDArray[np.float64]
    rotation: NDArray[np.float64] = field(default_factory=lambda: np.eye(3))
    _yaw: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # C-ordered float64 copies: what the compiled controller takes.
        object.__setattr__(self, 'position', np.array(self.position, dtype=np.float64, order='C'))
        object.__setattr__(self, 'rotation', np.array(self.rotation, dtype=np.float64, order='C'))
        object.__setattr__(self, '_yaw', math.atan2(float(self.rotation[1, 0]), float(self.rotation[0, 0])))

    @classmethod
    def level(cls, position: ArrayLike, yaw: float = 0.0) -> PoseSetpoint:
        """Level attitude (R e3 = e3, the hover of Section V) with heading ``yaw`` (rad)."""
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return cls(position=np.asarray(position, dtype=float), rotation=rot)

    @property
    def yaw(self) -> float:
        """Heading of R* (rad), the ZYX yaw."""
        return self._yaw


@njit(cache=True)
def _attitude_error(rotation: Matrix, desired: Matrix) -> Vector:
    """e_R = 1/2 vee(R_d^T R - R^T R_d) (see :func:`attitude_error`), on rows."""
    # m = R_d^T R; only its off-diagonal entries enter
    m01 = desired[0][0] * rotation[0][1] + desired[1][0] * rotation[1][1] + desired[2][0] * rotation[2][1]
    m02 = desired[0][0] * rotation[0][2] + desired[1][0] * rotation[1][2] + desired[2][0] * rotation[2][2]
    m10 = desired[0][1] * rotation[0][0] + desired[1][1] * rotation[1][0] + desired[2][1] * rotation[2][0]
    m12 = desired[0][1] * rotation[0][2] + desired[1][1] * rotation[1][2] + desired[2][1] * rotation[2][2]
    m20 = desired[0][2] * rotation[0][0] + desired[1][2] * rotation[1][0] + desired[2][2] * rotation[2][0]
    m21 = desired[0][2] * rotation[0][1] + desired[1][2] * rotation[1][1] + desired[2][2] * rotation[2][1]
    return (0.5 * (m21 - m12), 0.5 * (m02 - m20), 0.5 * (m10 - m01))


@njit(cache=True)
def _thrust_attitude(force_world: Vector, yaw: float, max_tilt: float) -> Matrix:
    """R_d of :func:`thrust_attitude`, on rows."""
    f0, f1, f2 = force_world
    horizontal = math.hypot(f0, f1)
    norm = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    if norm < MIN_THRUST_DIRECTION:
        b3 = (0.0, 0.0, 1.0)
    else:
        b3 = (-f0 / norm, -f1 / norm, -f2 / norm)
        if b3[2] < math.cos(max_tilt):  # tilted more than max_tilt (or pointing down)
            if horizontal < MIN_THRUST_DIRECTION:
                b3 = (0.0, 0.0, 1.0)
            else:  # b3 = -f/|f|: its horizontal part points along -f_h
                b3 = (-f0 / horizontal * math.sin(max_tilt), -f1 / horizontal * math.sin(max_tilt), math.cos(max_tilt))
    c = vector3.cross(b3, (math.cos(yaw), math.sin(yaw), 0.0))
    length = math.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])  # |b3 x heading| >= cos(max_tilt) > 0
    b2 = (c[0] / length, c[1] / length, c[2] / length)
    b1 = vector3.cross(b2, b3)
    return ((b1[0], b2[0], b3[0]), (b1[1], b2[1], b3[1]), (b1[2], b2[2], b3[2]))


def _as_rows(matrix: ArrayLike) -> Matrix:
    (a, b, c), (d, e, f), (g, h, i) = np.asarray(matrix, dtype=float).reshape(3, 3).tolist()
    return ((a, b, c), (d, e, f), (g, h, i))


def attitude_error(rotation: ArrayLike, desired: ArrayLike) -> NDArray[np.float64]:
    """e_R = 1/2 vee(R_d^T R - R^T R_d), body FRD (3,); |e_R| = sin(angle between R and R_d)."""
    return np.array(_attitude_error(_as_rows(rotation), _as_rows(desired)))


@njit('float64(float64[:, :], float64[:, :])', cache=True)
def _rotation_angle(rotation: NDArray[np.float64], desired: NDArray[np.float64]) -> float:
    """:func:`rotation_angle` on (3, 3) arrays: ``acos((trace(R_d^T R) - 1) / 2)``."""
    trace = 0.0
    for i in range(3):
        for k in range(3):
            trace += desired[k, i] * rotation[k, i]
    return math.acos(min(1.0, max(-1.0, 0.5 * (trace - 1.0))))


_rotation_angle_entry = entry_point(_rotation_angle)


def rotation_angle(rotation: ArrayLike, desired: ArrayLike) -> float:
    """Angle (rad) of the rotation R_d^T R, in [0, pi]."""
    return float(_rotation_angle_entry(np.asarray(rotation, dtype=np.float64), np.asarray(desired, dtype=np.float64)))


def thrust_attitude(force_world: ArrayLike, yaw: float, max_tilt: float) -> NDArray[np.float64]:
    """R_d whose thrust (-body z) points along ``force_world`` (world NED), tilt <= max_tilt, heading yaw.

    (3, 3) body FRD -> world NED. A force with no upward part keeps the tilt at
    ``max_tilt`` towards its horizontal direction.
    """
    f0, f1, f2 = np.asarray(force_world, dtype=float).reshape(3).tolist()
    return np.array(_thrust_attitude((f0, f1, f2), float(yaw), float(max_tilt)))


#: The vector gains of :class:`ControllerGains` in the order of the rows of
#: :func:`pose_control`'s ``gains`` (6, 3).
GAIN_ROWS = ('position_kp', 'position_ki', 'position_kd', 'integral_limit', 'attitude_kp', 'attitude_kd')

#: Layout of the state vector :func:`pose_control` takes: ``[p (3), v (3), R (9, row-major), omega (3)]``.
STATE_SIZE = 18


@njit(cache=True, inline='always')
def _position_axis(
    axis: int,
    state: NDArray[np.float64],
    setpoint_position: NDArray[np.float64],
    dt: float,
    saturated: bool,
    gains: NDArray[np.float64],
    integral: NDArray[np.float64],
    new_integral: NDArray[np.float64],
) -> float:
    """One world NED axis of the position loop (arguments as :func:`pose_control`): writes
    the integral of ``p - p*`` into ``new_integral[axis]`` and returns a_cmd (m/s^2)."""
    error = state[axis] - setpoint_position[axis]
    value = integral[axis]
    ki = gains[1, axis]
    if not saturated:
        # anti-windup bound: |ki * integral| <= integral_limit, axis by axis
        bound = gains[3, axis] / ki if ki > 0 else 0.0
        value = min(max(value + error * dt, -bound), bound)
    new_integral[axis] = value
    return -gains[0, axis] * error - gains[2, axis] * state[3 + axis] - ki * value


@njit(
    'boolean(float64[::1], float64[::1], float64[:, ::1], float64, float64, boolean, float64[::1], float64[::1],'
    ' float64[::1], float64[:, ::1], float64[:, ::1], float64, float64, float64[:, ::1], boolean, float64)',
    cache=True,
    **ALLOCATION_FREE,
    inline='always',
)
def pose_control(
    state: NDArray[np.float64],
    setpoint_position: NDArray[np.float64],
    setpoint_rotation: NDArray[np.float64],
    setpoint_yaw: float,
    dt: float,
    saturated: bool,
    integral: NDArray[np.float64],
    new_integral: NDArray[np.float64],
    wrench: NDArray[np.float64],
    desired: NDArray[np.float64],
    gains: NDArray[np.float64],
    mass: float,
    gravity: float,
    inertia: NDArray[np.float64],
    fully_actuated: bool,
    max_tilt: float,
) -> bool:
    """One step of the pose controller (the module docstring's laws), compiled.

    Args:
        state: (18,) ``[p (m), v (m/s)]`` world NED, R body FRD -> world NED (row-major),
            omega (rad/s) body FRD.
        setpoint_position, setpoint_rotation, setpoint_yaw: p* (3,) world NED, R* (3, 3),
            its yaw (rad).
        dt: time since the previous step (s), > 0; saturated: freeze the integral.
        integral: (3,) integral of p - p* (m s), world NED, read only.
        gains: (6, 3) the rows :data:`GAIN_ROWS`.
        mass, gravity, inertia: M_m (kg), g (m/s^2), J_m (3, 3) body FRD (kg m^2).
        fully_actuated: the ``fa`` mode, else ``vt``; max_tilt (rad) for ``vt``.

    Writes ``new_integral`` (3,), ``wrench`` (6,) ``[f_c; tau_c]`` body FRD (N, N m) and
    ``desired`` R_d (3, 3). Returns False, writing nothing, if an input is not finite.
    """
    for i in range(state.shape[0]):
        if not math.isfinite(state[i]):
            return False
    for i in range(3):
        if not math.isfinite(setpoint_position[i]):
            return False
        for j in range(3):
            if not math.isfinite(setpoint_rotation[i, j]):
                return False
    a0 = _position_axis(0, state, setpoint_position, dt, saturated, gains, integral, new_integral)
    a1 = _position_axis(1, state, setpoint_position, dt, saturated, gains, integral, new_integral)
    a2 = _position_axis(2, state, setpoint_position, dt, saturated, gains, integral, new_integral)
    force_world = (mass * a0, mass * a1, mass * (a2 - gravity))  # M (a_cmd - g e3)
    rotation = vector3.rows(state, 6)
    if fully_actuated:
        target = vector3.matrix(setpoint_rotation)
        force_body = vector3.apply_transposed(rotation, force_world)
    else:
        target = _thrust_attitude(force_world, setpoint_yaw, max_tilt)
        thrust = force_world[0] * rotation[0][2] + force_world[1] * rotation[1][2] + force_world[2] * rotation[2][2]
        force_body = (0.0, 0.0, thrust)
    e_r = _attitude_error(rotation, target)
    omega = (state[15], state[16], state[17])
    kr, kw = gains[4], gains[5]
    j_m = vector3.matrix(inertia)
    angular = (
        -kr[0] * e_r[0] - kw[0] * omega[0],
        -kr[1] * e_r[1] - kw[1] * omega[1],
        -kr[2] * e_r[2] - kw[2] * omega[2],
    )
    feedback = vector3.apply(j_m, angular)
    gyroscopic = vector3.cross(omega, vector3.apply(j_m, omega))
    for i in range(3):
        wrench[i] = force_body[i]
        wrench[3 + i] = feedback[i] + gyroscopic[i]
        for j in range(3):
            desired[i, j] = target[i][j]
    return True


_pose_control = entry_point(pose_control)


class PoseController:
    """Pose setpoint -> desired body wrench ``[f_c; tau_c]`` (FRD, N and N m); see the module docstring.

    Both :meth:`update` and :meth:`update_state` run the one compiled step, :func:`pose_control`.

    Args:
        vehicle: gives M_m, J_m and g (payload included).
        mode: fully actuated or vectored thrust (see :func:`select_mode`).
        gains: the gains.
    """

    def __init__(self, vehicle: Vehicle, mode: ControlMode | str, gains: ControllerGains = DEFAULT_GAINS) -> None:
        self.vehicle = vehicle
        self.mode = ControlMode(mode)
        self.gains = gains
        self.mass = vehicle.total_mass
        self.inertia = np.array(vehicle.inertia, dtype=np.float64)
        self.gravity = vehicle.gravity
        self.integral = np.zeros(3)  # integral of (p - p*), world NED (m s)
        self.desired_rotation = np.eye(3)  # R_d of the last update, body FRD -> world NED (updated in place)
        # pose_control's last arguments: the gains (6, 3) and the vehicle.
        gain_rows = np.array([getattr(gains, name) for name in GAIN_ROWS], dtype=np.float64)
        fully_actuated = self.mode is ControlMode.FULLY_ACTUATED
        self._constants = (gain_rows, self.mass, self.gravity, self.inertia, fully_actuated, float(gains.max_tilt))

    def reset(self) -> None:
        """Zero the integral (e.g. on a new setpoint source or after a restart)."""
        self.integral = np.zeros(3)

    def update(
        self,
        position: ArrayLike,
        velocity: ArrayLike,
        rotation: ArrayLike,
        angular_velocity: ArrayLike,
        setpoint: PoseSetpoint,
        dt: float,
        saturated: bool = False,
    ) -> NDArray[np.float64]:
        """One control step: the desired body wrench (6,) ``[f_x, f_y, f_z, tau_x, tau_y, tau_z]`` FRD.

        Args:
            position, velocity: p, v (3,) world NED (m, m/s).
            rotation: R (3, 3) body FRD -> world NED.
            angular_velocity: omega (3,) body FRD (rad/s).
            setpoint: p*, R*.
            dt: time since the previous update (s), for the integral.
            saturated: the allocator's last status was ``saturated``: freeze the integral.

        Raises:
            ValueError: a non-finite input or dt <= 0 (the integral is not touched).
        """
        p = np.asarray(position, dtype=float)
        v = np.asarray(velocity, dtype=float)
        rot = np.asarray(rotation, dtype=float)
        w = np.asarray(angular_velocity, dtype=float)
        if p.shape != (3,) or v.shape != (3,) or w.shape != (3,) or rot.shape != (3, 3):
            raise ValueError('controller input contains NaN or Inf, or has the wrong shape')
        return self.update_state(np.concatenate([p, v, rot.reshape(-1), w]), setpoint, dt, saturated)

    def update_state(
        self, state: NDArray[np.float64], setpoint: PoseSetpoint, dt: float, saturated: bool = False
    ) -> NDArray[np.float64]:
        """:meth:`update` on the state vector ``[p (3), v (3), R (9, row-major), omega (3)]``
        (18,) float64, frames and units as there (what the headless loop records)."""
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f'dt must be finite and > 0, got {dt}')
        integral, wrench = np.empty(3), np.empty(6)  # new arrays: a caller may keep the previous ones
        ok = state.shape == (STATE_SIZE,) and _pose_control(
            state, setpoint.position, setpoint.rotation, setpoint.yaw, float(dt), bool(saturated), self.integral,
            integral, wrench, self.desired_rotation, *self._constants,
        )  # fmt: skip
        if not ok:
            raise ValueError('controller input contains NaN or Inf, or has the wrong shape')
        self.integral = integral
        return wrench


__all__ = [
    'AUTO_MODE',
    'DEFAULT_GAINS',
    'ControlMode',
    'ControllerGains',
    'PoseController',
    'PoseSetpoint',
    'attitude_error',
    'gains_from_parameters',
    'gains_to_parameters',
    'load_controller_gains',
    'rotation_angle',
    'select_mode',
    'thrust_attitude',
]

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
from numpy.typing import ArrayLike, NDArray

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

E3 = np.array([0.0, 0.0, 1.0])
E3.setflags(write=False)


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

    @classmethod
    def level(cls, position: ArrayLike, yaw: float = 0.0) -> PoseSetpoint:
        """Level attitude (R e3 = e3, the hover of Section V) with heading ``yaw`` (rad)."""
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return cls(position=np.asarray(position, dtype=float).copy(), rotation=rot)

    @property
    def yaw(self) -> float:
        """Heading of R* (rad), the ZYX yaw."""
        return math.atan2(float(self.rotation[1, 0]), float(self.rotation[0, 0]))


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """a x b for 3-vectors (np.cross is ten times slower on one pair)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def attitude_error(rotation: ArrayLike, desired: ArrayLike) -> NDArray[np.float64]:
    """e_R = 1/2 vee(R_d^T R - R^T R_d), body FRD (3,); |e_R| = sin(angle between R and R_d)."""
    rot, des = np.asarray(rotation, dtype=float), np.asarray(desired, dtype=float)
    m = des.T @ rot
    m = 0.5 * (m - m.T)
    return np.array([m[2, 1], m[0, 2], m[1, 0]])


def rotation_angle(rotation: ArrayLike, desired: ArrayLike) -> float:
    """Angle (rad) of the rotation R_d^T R, in [0, pi]."""
    m = np.asarray(desired, dtype=float).T @ np.asarray(rotation, dtype=float)
    return math.acos(min(1.0, max(-1.0, 0.5 * (float(np.trace(m)) - 1.0))))


def thrust_attitude(force_world: ArrayLike, yaw: float, max_tilt: float) -> NDArray[np.float64]:
    """R_d whose thrust (-body z) points along ``force_world`` (world NED), tilt <= max_tilt, heading yaw.

    (3, 3) body FRD -> world NED. A force with no upward part keeps the tilt at
    ``max_tilt`` towards its horizontal direction.
    """
    f = np.asarray(force_world, dtype=float)
    horizontal = math.hypot(f[0], f[1])
    norm = float(np.linalg.norm(f))
    if norm < MIN_THRUST_DIRECTION:
        b3 = E3.copy()
    else:
        b3 = -f / norm
        if b3[2] < math.cos(max_tilt):  # tilted more than max_tilt (or pointing down)
            if horizontal < MIN_THRUST_DIRECTION:
                b3 = E3.copy()
            else:
                # b3 = -f/|f|: its horizontal part points along -f_h
                b3 = np.array(
                    [
                        -f[0] / horizontal * math.sin(max_tilt),
                        -f[1] / horizontal * math.sin(max_tilt),
                        math.cos(max_tilt),
                    ]
                )
    heading = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    b2 = _cross(b3, heading)
    b2 /= math.sqrt(float(b2 @ b2))  # |b3 x heading| >= cos(max_tilt) > 0
    b1 = _cross(b2, b3)
    return np.column_stack([b1, b2, b3])


class PoseController:
    """Pose setpoint -> desired body wrench ``[f_c; tau_c]`` (FRD, N and N m); see the module docstring.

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
        self.inertia = np.array(vehicle.inertia)
        self.gravity = vehicle.gravity
        self.integral = np.zeros(3)  # integral of (p - p*), world NED (m s)
        self.desired_rotation = np.eye(3)  # R_d of the last update, body FRD -> world NED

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
        total = float(p.sum() + v.sum() + rot.sum() + w.sum() + setpoint.position.sum() + setpoint.rotation.sum())
        if not math.isfinite(total) or p.shape != (3,) or v.shape != (3,) or w.shape != (3,) or rot.shape != (3, 3):
            raise ValueError('controller input contains NaN or Inf, or has the wrong shape')
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f'dt must be finite and > 0, got {dt}')
        g = self.gains
        error = p - setpoint.position
        if not saturated:
            self.integral = self.integral + error * dt
            # anti-windup bound: |ki * integral| <= integral_limit, axis by axis
            active = g.position_ki > 0
            bound = np.where(active, g.integral_limit / np.where(active, g.position_ki, 1.0), 0.0)
            self.integral = np.clip(self.integral, -bound, bound)
        accel = -g.position_kp * error - g.position_kd * v - g.position_ki * self.integral
        force_world = self.mass * (accel - self.gravity * E3)
        if self.mode is ControlMode.FULLY_ACTUATED:
            desired = np.asarray(setpoint.rotation, dtype=float)
            force_body = rot.T @ force_world
        else:
            desired = thrust_attitude(force_world, setpoint.yaw, g.max_tilt)
            force_body = np.array([0.0, 0.0, float(force_world @ rot[:, 2])])
        self.desired_rotation = desired
        e_r = attitude_error(rot, desired)
        j = self.inertia
        torque = j @ (-g.attitude_kp * e_r - g.attitude_kd * w) + _cross(w, j @ w)
        return np.concatenate([force_body, torque])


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

"""Output maps: which autopilot output drives which actuator, and how (YAML -> :class:`OutputMap`).

A module command is ``[T (N), alpha_x, alpha_y, alpha_z (rad)]`` (eq. 1). Each of the
``N x 4`` actuators is mapped to exactly one output of one autopilot link:

* a fan: ``T -> throttle u in [0, 1]`` by inverting the thrust curve
  ``T(u) = c0 + c1 u + c2 u^2`` (a quadratic fits ducted fans; ``c2 = 0`` is linear),
  then ``PWM = pwm_min + u (pwm_max - pwm_min)``;
* a vane servo: ``PWM = pwm_trim + direction * pwm_range * alpha / angle_range``,
  clipped to ``[pwm_min, pwm_max]``.

Back-ends that take normalised values (PX4) send
``2 (PWM - pwm_min) / (pwm_max - pwm_min) - 1`` in ``[-1, 1]``: set ``pwm_min`` and
``pwm_max`` to the autopilot output's own PWM limits. The neutral (failsafe) output is
``u = 0`` for fans and ``pwm_trim`` for vanes.

Schema (see ``config/mavlink/planar3_ardupilot.yaml``)::

    modules: 3                       # number of modules covered (checked against the vehicle)
    thrust:                          # defaults for every fan output
      curve: [0.0, 0.0, 24.0]        # c0, c1, c2 (N): T(u) = c0 + c1 u + c2 u^2
      pwm_min: 1100                  # us at u = 0 (the neutral value)
      pwm_max: 1900                  # us at u = 1
    vane:                            # defaults for every vane servo
      angle_range: 0.4               # rad that moves the servo by pwm_range
      pwm_trim: 1500                 # us at alpha = 0 (the neutral value)
      pwm_range: 400                 # us from trim at |alpha| = angle_range
      pwm_min: 1000                  # us, hard limits
      pwm_max: 2000
      direction: 1                   # +1 or -1
    links:
      - name: fc                     # unique label (diagnostics, topics)
        url: udpin:127.0.0.1:14540   # udpin:/udpout:HOST:PORT, tcp:HOST:PORT, serial:DEVICE[:BAUD]
        backend: ardupilot_rc_override
        target_system: 1
        target_component: 1
        failsafe: release            # neutral | release (release: rc override only)
        group: 0                     # px4_legacy_actuator_control only: control group 0-3
        channels:                    # module index -> outputs of [thrust, vane_x, vane_y, vane_z]
          0: [1, 2, 3, 4]
        overrides:                   # optional per-actuator changes of the defaults
          - {module: 0, actuator: vane_x, direction: -1, pwm_trim: 1520}
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from modular_vtol_model.errors import ConfigError
from modular_vtol_model.model.paths import resolve_path
from modular_vtol_model.model.yaml_fields import mapping, no_unknown, number, read_yaml_file

#: Actuator names in the order of a module command row.
ACTUATORS = ('thrust', 'vane_x', 'vane_y', 'vane_z')
THRUST = 0

#: Widest PWM any back-end accepts (us); MAVLink fields are uint16 and servos live here.
PWM_LIMITS = (500.0, 2500.0)

#: URL schemes a link can use.
URL_SCHEMES = ('udpin', 'udpout', 'tcp', 'serial')


class Backend(str, Enum):
    """How a link drives its outputs."""

    ARDUPILOT_RC_OVERRIDE = 'ardupilot_rc_override'  # RC_CHANNELS_OVERRIDE (#70), RC pass-through outputs
    ARDUPILOT_SET_SERVO = 'ardupilot_set_servo'  # COMMAND_LONG MAV_CMD_DO_SET_SERVO (#183)
    PX4_SET_ACTUATOR = 'px4_set_actuator'  # COMMAND_LONG MAV_CMD_DO_SET_ACTUATOR (#187), PX4 >= 1.14
    PX4_LEGACY_ACTUATOR_CONTROL = 'px4_legacy_actuator_control'  # SET_ACTUATOR_CONTROL_TARGET (#139), PX4 < 1.14


#: Valid output numbers per back-end: RC channels 1-18, ArduPilot servos 1-32,
#: PX4 "Peripheral via Actuator Set 1-6", legacy control-group indices 1-8.
CHANNEL_RANGES = {
    Backend.ARDUPILOT_RC_OVERRIDE: (1, 18),
    Backend.ARDUPILOT_SET_SERVO: (1, 32),
    Backend.PX4_SET_ACTUATOR: (1, 6),
    Backend.PX4_LEGACY_ACTUATOR_CONTROL: (1, 8),
}


class FailsafeAction(str, Enum):
    """What a link's outputs do on stale commands or link loss."""

    NEUTRAL = 'neutral'  # fans at u = 0, vanes at trim
    RELEASE = 'release'  # hand the channels back to the RC radio (rc override only)


@dataclass(frozen=True)
class ThrustCurve:
    """``T(u) = c0 + c1 u + c2 u^2`` (N) over throttle ``u`` in [0, 1], increasing.

    >>> curve = ThrustCurve((0.0, 0.0, 24.0))
    >>> float(curve.throttle(6.0))
    0.5
    >>> float(curve.throttle(-1.0)), float(curve.throttle(100.0))
    (0.0, 1.0)
    """

    coefficients: tuple[float, float, float]

    def thrust(self, throttle: NDArray[np.float64] | float) -> NDArray[np.float64]:
        """T (N) at throttle ``u`` (clipped to [0, 1])."""
        u = np.clip(np.asarray(throttle, dtype=float), 0.0, 1.0)
        c0, c1, c2 = self.coefficients
        return c0 + c1 * u + c2 * u * u

    def throttle(self, thrust: NDArray[np.float64] | float) -> NDArray[np.float64]:
        """Throttle ``u`` in [0, 1] giving ``thrust`` (N); saturates outside [T(0), T(1)]."""
        c0, c1, c2 = self.coefficients
        t = np.clip(np.asarray(thrust, dtype=float), c0, c0 + c1 + c2)
        if c2 == 0.0:
            return np.clip((t - c0) / c1, 0.0, 1.0)
        # Root of c2 u^2 + c1 u + (c0 - t) = 0 in [0, 1] in the cancellation-free form
        # (c1 >= 0 by validation); the denominator is 0 only at t = c0 with c1 = 0.
        denominator = c1 + np.sqrt(np.maximum(c1 * c1 - 4.0 * c2 * (c0 - t), 0.0))
        safe = np.where(denominator > 0.0, denominator, 1.0)
        return np.clip(np.where(denominator > 0.0, 2.0 * (t - c0) / safe, 0.0), 0.0, 1.0)


@dataclass(frozen=True)
class OutputSpec:
    """One actuator -> one autopilot output.

    Attributes:
        module: module index (0-based).
        actuator: index in the command row (0 thrust, 1-3 vanes x, y, z).
        channel: output number on the link (1-based, meaning per back-end).
        pwm_min, pwm_max: us; for fans the values at u = 0 and u = 1, for vanes hard limits.
        pwm_trim: us at alpha = 0 (vanes; fans use pwm_min as neutral).
        pwm_range: us away from trim at |alpha| = angle_range (vanes).
        angle_range: rad (vanes).
        direction: +1 or -1 (vanes).
        curve: thrust curve (fans).
    """

    module: int
    actuator: int
    channel: int
    pwm_min: float
    pwm_max: float
    pwm_trim: float = 0.0
    pwm_range: float = 0.0
    angle_range: float = 1.0
    direction: int = 1
    curve: ThrustCurve | None = None

    @property
    def is_thrust(self) -> bool:
        return self.actuator == THRUST

    @property
    def neutral_pwm(self) -> float:
        """Output at zero throttle (fans) or zero angle (vanes), us."""
        return self.pwm_min if self.is_thrust else self.pwm_trim

    def pwm(self, value: float) -> float:
        """us for a thrust (N) or vane angle (rad)."""
        if self.curve is not None:
            u = float(self.curve.throttle(value))
            return self.pwm_min + u * (self.pwm_max - self.pwm_min)
        deflection = self.direction * self.pwm_range * value / self.angle_range
        return float(np.clip(self.pwm_trim + deflection, self.pwm_min, self.pwm_max))

    def value(self, pwm: float) -> float:
        """Inverse of :meth:`pwm`: thrust (N) or vane angle (rad) of an output in us."""
        if self.curve is not None:
            u = (pwm - self.pwm_min) / (self.pwm_max - self.pwm_min)
            return float(self.curve.thrust(u))
        return (pwm - self.pwm_trim) * self.angle_range / (self.direction * self.pwm_range)

    def normalised(self, pwm: float) -> float:
        """us -> [-1, 1] over [pwm_min, pwm_max] (PX4 actuator values)."""
        return float(np.clip(2.0 * (pwm - self.pwm_min) / (self.pwm_max - self.pwm_min) - 1.0, -1.0, 1.0))


@dataclass(frozen=True)
class LinkSpec:
    """One autopilot link and the outputs it drives."""

    name: str
    url: str
    backend: Backend
    target_system: int
    target_component: int
    failsafe: FailsafeAction
    outputs: tuple[OutputSpec, ...]
    group: int = 0

    def pwm(self, commands: NDArray[np.float64]) -> NDArray[np.float64]:
        """(K,) output values in us of (N, 4) commands, in the order of ``outputs``."""
        return np.array([o.pwm(float(commands[o.module, o.actuator])) for o in self.outputs])

    def neutral_pwm(self) -> NDArray[np.float64]:
        """(K,) neutral output values in us."""
        return np.array([o.neutral_pwm for o in self.outputs])


@dataclass(frozen=True)
class OutputMap:
    """All links of a vehicle; every one of the ``n_modules x 4`` actuators mapped once."""

    n_modules: int
    links: tuple[LinkSpec, ...]
    source: str = '<mapping>'

    def link(self, name: str) -> LinkSpec:
        for spec in self.links:
            if spec.name == name:
                return spec
        raise KeyError(name)

    def with_urls(self, urls: Mapping[str, str]) -> OutputMap:
        """A copy with the URLs of the named links replaced (e.g. from ROS parameters)."""
        unknown = set(urls) - {spec.name for spec in self.links}
        if unknown:
            raise ConfigError(self.source, 'links', f'no link named {sorted(unknown)}')
        for name, url in urls.items():
            _url(url, self.source, f'links[{name}].url')
        links = tuple(replace(spec, url=urls.get(spec.name, spec.url)) for spec in self.links)
        return replace(self, links=links)


# ----- loading ------------------------------------------------------------------------------
_TOP_KEYS = {'modules', 'thrust', 'vane', 'links'}
_THRUST_KEYS = {'curve', 'pwm_min', 'pwm_max'}
_VANE_KEYS = {'angle_range', 'pwm_trim', 'pwm_range', 'pwm_min', 'pwm_max', 'direction'}
_LINK_KEYS = {
    'name',
    'url',
    'backend',
    'target_system',
    'target_component',
    'failsafe',
    'group',
    'channels',
    'overrides',
}


def load_output_map(path: str | Path, n_modules: int | None = None) -> OutputMap:
    """Read and validate an output-map YAML file.

    Args:
        path: the file, or ``package://<package>/<path>`` (:mod:`modular_vtol_model.model.paths`).
        n_modules: the vehicle's module count, if known; the map must match it.

    Raises:
        ConfigError: unreadable file, bad YAML, an unknown/missing/out-of-range field,
            an actuator mapped twice or not at all, or an output used twice on a link.
    """
    data = read_yaml_file(resolve_path(path))  # a plain path or package://PKG/PATH
    return output_map_from_mapping(data, source=str(path), n_modules=n_modules)


def output_map_from_mapping(data: Any, source: str = '<mapping>', n_modules: int | None = None) -> OutputMap:
    """Validate an already parsed output map (same schema as the file)."""
    top = mapping(data, source, '<root>')
    no_unknown(top, _TOP_KEYS, source, '')
    for key in ('modules', 'thrust', 'vane', 'links'):
        if key not in top:
            raise ConfigError(source, key, 'missing (required)')
    count = _integer(top['modules'], source, 'modules', 1, 1000)
    if n_modules is not None and count != n_modules:
        raise ConfigError(source, 'modules', f'map covers {count} modules, the vehicle has {n_modules}')
    thrust = _thrust_defaults(top['thrust'], source)
    vane = _vane_defaults(top['vane'], source)
    links_data = top['links']
    if not isinstance(links_data, list) or not links_data:
        raise ConfigError(source, 'links', 'must be a non-empty list')
    links = tuple(_link(entry, k, count, thrust, vane, source) for k, entry in enumerate(links_data))
    names = [spec.name for spec in links]
    if len(set(names)) != len(names):
        raise ConfigError(source, 'links', f'link names must be unique, got {names}')
    mapped = [(o.module, o.actuator) for spec in links for o in spec.outputs]
    for module in range(count):
        for actuator, label in enumerate(ACTUATORS):
            uses = mapped.count((module, actuator))
            if uses != 1:
                problem = 'not mapped to any output' if uses == 0 else f'mapped {uses} times'
                raise ConfigError(source, 'links', f'module {module} {label}: {problem}')
    return OutputMap(n_modules=count, links=links, source=source)


def _thrust_defaults(value: Any, source: str) -> dict[str, Any]:
    data = mapping(value, source, 'thrust')
    no_unknown(data, _THRUST_KEYS, source, 'thrust.')
    for key in _THRUST_KEYS:
        if key not in data:
            raise ConfigError(source, f'thrust.{key}', 'missing (required)')
    curve = data['curve']
    if not isinstance(curve, list) or len(curve) != 3:
        raise ConfigError(source, 'thrust.curve', 'must be [c0, c1, c2] (N): T(u) = c0 + c1 u + c2 u^2')
    c0, c1, c2 = (number(c, source, f'thrust.curve[{k}]') for k, c in enumerate(curve))
    # T'(u) = c1 + 2 c2 u is linear in u, so it is >= 0 on [0, 1] iff it is at both ends.
    if c1 < 0 or c1 + 2 * c2 < 0 or c1 + c2 <= 0:
        raise ConfigError(
            source, 'thrust.curve', 'must increase over u in [0, 1] (c1 >= 0, c1 + 2 c2 >= 0, T(1) > T(0))'
        )
    return {'curve': ThrustCurve((c0, c1, c2)), **_pwm_pair(data, source, 'thrust')}


def _vane_defaults(value: Any, source: str) -> dict[str, Any]:
    data = mapping(value, source, 'vane')
    no_unknown(data, _VANE_KEYS, source, 'vane.')
    for key in _VANE_KEYS:
        if key not in data:
            raise ConfigError(source, f'vane.{key}', 'missing (required)')
    return _vane_fields(data, source, 'vane', _pwm_pair(data, source, 'vane'))


def _vane_fields(data: Mapping[str, Any], source: str, prefix: str, limits: dict[str, float]) -> dict[str, Any]:
    fields = dict(limits)
    if 'angle_range' in data:
        fields['angle_range'] = number(data['angle_range'], source, f'{prefix}.angle_range', positive=True)
    if 'pwm_range' in data:
        fields['pwm_range'] = number(data['pwm_range'], source, f'{prefix}.pwm_range', positive=True)
    if 'pwm_trim' in data:
        fields['pwm_trim'] = _pwm(data['pwm_trim'], source, f'{prefix}.pwm_trim')
    if 'direction' in data:
        direction = data['direction']
        if direction not in (1, -1) or isinstance(direction, bool):
            raise ConfigError(source, f'{prefix}.direction', f'must be 1 or -1, got {direction!r}')
        fields['direction'] = int(direction)
    return fields


def _pwm_pair(
    data: Mapping[str, Any], source: str, prefix: str, defaults: Mapping[str, float] | None = None
) -> dict[str, float]:
    base = defaults or {}
    low = _pwm(data['pwm_min'], source, f'{prefix}.pwm_min') if 'pwm_min' in data else base['pwm_min']
    high = _pwm(data['pwm_max'], source, f'{prefix}.pwm_max') if 'pwm_max' in data else base['pwm_max']
    if high <= low:
        raise ConfigError(source, f'{prefix}.pwm_max', f'must be > pwm_min ({low:g}), got {high:g}')
    return {'pwm_min': low, 'pwm_max': high}


def _link(
    entry: Any, index: int, n_modules: int, thrust: dict[str, Any], vane: dict[str, Any], source: str
) -> LinkSpec:
    prefix = f'links[{index}]'
    data = mapping(entry, source, prefix)
    no_unknown(data, _LINK_KEYS, source, prefix + '.')
    for key in ('name', 'url', 'backend', 'target_system', 'channels'):
        if key not in data:
            raise ConfigError(source, f'{prefix}.{key}', 'missing (required)')
    name = data['name']
    if not isinstance(name, str) or not name or not name.replace('_', '').isalnum():
        raise ConfigError(source, f'{prefix}.name', f'must be a non-empty word (letters, digits, _), got {name!r}')
    url = _url(data['url'], source, f'{prefix}.url')
    backend = _enum(Backend, data['backend'], source, f'{prefix}.backend')
    failsafe = _enum(FailsafeAction, data.get('failsafe', FailsafeAction.NEUTRAL.value), source, f'{prefix}.failsafe')
    if failsafe is FailsafeAction.RELEASE and backend is not Backend.ARDUPILOT_RC_OVERRIDE:
        raise ConfigError(
            source, f'{prefix}.failsafe', f"'release' needs backend ardupilot_rc_override, not {backend.value}"
        )
    target_system = _integer(data['target_system'], source, f'{prefix}.target_system', 1, 255)
    target_component = _integer(data.get('target_component', 1), source, f'{prefix}.target_component', 0, 255)
    group = _integer(data.get('group', 0), source, f'{prefix}.group', 0, 3)
    low, high = CHANNEL_RANGES[backend]
    channels = mapping(data['channels'], source, f'{prefix}.channels')
    overrides = _overrides(data.get('overrides', []), source, prefix)
    outputs: list[OutputSpec] = []
    for module, row in channels.items():
        field = f'{prefix}.channels[{module}]'
        if isinstance(module, bool) or not isinstance(module, int) or not 0 <= module < n_modules:
            raise ConfigError(source, field, f'module index must be an integer in [0, {n_modules - 1}]')
        if not isinstance(row, list) or len(row) != len(ACTUATORS):
            raise ConfigError(
                source, field, 'must list 4 outputs [thrust, vane_x, vane_y, vane_z] (null: not on this link)'
            )
        for actuator, channel in enumerate(row):
            if channel is None:
                continue
            output = _integer(channel, source, f'{field}[{actuator}]', low, high)
            fields = dict(thrust if actuator == THRUST else vane)
            change = overrides.get((module, actuator), {})
            if actuator == THRUST:
                fields.update(_pwm_pair(change, source, f'{prefix}.overrides', fields))
            else:
                fields.update(
                    _vane_fields(
                        change, source, f'{prefix}.overrides', _pwm_pair(change, source, f'{prefix}.overrides', fields)
                    )
                )
            spec = OutputSpec(module=module, actuator=actuator, channel=output, **fields)
            if not spec.is_thrust and not spec.pwm_min <= spec.pwm_trim <= spec.pwm_max:
                raise ConfigError(
                    source, field, f'{ACTUATORS[actuator]}: pwm_trim {spec.pwm_trim:g} outside [pwm_min, pwm_max]'
                )
            outputs.append(spec)
    used = [o.channel for o in outputs]
    duplicates = sorted({c for c in used if used.count(c) > 1})
    if duplicates:
        raise ConfigError(source, f'{prefix}.channels', f'outputs used twice: {duplicates}')
    unused = set(overrides) - {(o.module, o.actuator) for o in outputs}
    if unused:
        stray_module, stray_actuator = sorted(unused)[0]
        raise ConfigError(
            source,
            f'{prefix}.overrides',
            f'module {stray_module} {ACTUATORS[stray_actuator]} is not an output of this link',
        )
    return LinkSpec(
        name=name,
        url=url,
        backend=backend,
        target_system=target_system,
        target_component=target_component,
        failsafe=failsafe,
        outputs=tuple(outputs),
        group=group,
    )


def _overrides(value: Any, source: str, prefix: str) -> dict[tuple[int, int], Mapping[str, Any]]:
    field = f'{prefix}.overrides'
    if not isinstance(value, list):
        raise ConfigError(source, field, 'must be a list')
    allowed = _VANE_KEYS | {'module', 'actuator'}
    result: dict[tuple[int, int], Mapping[str, Any]] = {}
    for k, entry in enumerate(value):
        item = mapping(entry, source, f'{field}[{k}]')
        no_unknown(item, allowed, source, f'{field}[{k}].')
        module = _integer(item.get('module'), source, f'{field}[{k}].module', 0, 1000)
        actuator = item.get('actuator')
        if actuator not in ACTUATORS:
            raise ConfigError(
                source, f'{field}[{k}].actuator', f'must be one of {", ".join(ACTUATORS)}, got {actuator!r}'
            )
        index = ACTUATORS.index(actuator)
        if index == THRUST and set(item) - {'module', 'actuator', 'pwm_min', 'pwm_max'}:
            raise ConfigError(source, f'{field}[{k}]', 'a thrust output takes only pwm_min and pwm_max')
        result[(module, index)] = item
    return result


# ----- field validators -----------------------------------------------------------------------
def _url(value: Any, source: str, field: str) -> str:
    if not isinstance(value, str) or ':' not in value:
        raise ConfigError(source, field, f'must be SCHEME:ADDRESS with scheme in {URL_SCHEMES}, got {value!r}')
    scheme, _, rest = value.partition(':')
    if scheme not in URL_SCHEMES:
        raise ConfigError(source, field, f"unknown scheme '{scheme}' (known: {', '.join(URL_SCHEMES)})")
    if scheme != 'serial':
        host, _, port = rest.rpartition(':')
        if not host or not port.isdigit() or not 0 <= int(port) <= 65535:
            raise ConfigError(source, field, f'must be {scheme}:HOST:PORT, got {value!r}')
    elif not rest:
        raise ConfigError(source, field, 'must be serial:DEVICE[:BAUD]')
    return value


def _enum(kind: type[Enum], value: Any, source: str, field: str) -> Any:
    try:
        return kind(value)
    except ValueError:
        known = ', '.join(member.value for member in kind)
        raise ConfigError(source, field, f'unknown value {value!r} (known: {known})') from None


def _pwm(value: Any, source: str, field: str) -> float:
    return number(value, source, field, bounds=PWM_LIMITS, unit='us')


def _integer(value: Any, source: str, field: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(source, field, f'must be an integer, got {type(value).__name__}')
    if not low <= value <= high:
        raise ConfigError(source, field, f'must be in [{low}, {high}], got {value}')
    return value

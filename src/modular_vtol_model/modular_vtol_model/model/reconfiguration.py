"""Formations that change in flight: the formation a graph flies, and the one message
that changes it for every node at once.

A :class:`FlightFormation` is the vehicle (modules and payload, as a vehicle file
describes them), which of its inputs have failed, and a version. It changes by a
formation update: one JSON text (on a ROS topic, a ``std_msgs/String``), in one of two
forms::

    {"version": 4, "vehicle": {...vehicle file mapping...},
     "failed_modules": [2], "stuck_actuators": [{"module": 0, "actuator": "vane_x", "angle": 0.1}]}

    {"version": 5, "base": 4, "changes": [
        {"attach_payload": {"mass": 0.5, "position": [0.05, 0.0, 0.0]}},
        {"detach_payload": true},
        {"add_module": {"position": [0.7, 0.0, 0.0], "yaw": 0.0}},
        {"remove_module": 2},
        {"fail_module": 1}, {"recover_module": 1},
        {"stick_actuator": {"module": 0, "actuator": "vane_x", "angle": 0.1}},
        {"free_actuator": {"module": 0, "actuator": "vane_x"}}]}

The first (a whole formation) is what the suite's own publishers send: it holds
everything, so a node that missed earlier updates (or joined late) is brought up to date
by the last one alone. The second applies ``changes`` in order to the formation of
version ``base`` (a node on another version refuses it: it would change a formation it
does not fly). Module positions are in the structure frame FRD (m), yaws and angles in
rad, masses in kg, as in a vehicle file (``add_module`` takes either module form of the
file). A failed module is a stopped fan: its thrust is 0 and its vanes, in a stream
that no longer flows, make nothing (eq. 2); a stuck actuator holds its ``angle`` (rad; a
thrust actuator: ``thrust`` in N) whatever is commanded. Removing a module renumbers the
ones after it, their failures with them.

Every update goes through the one vehicle loader
(:func:`modular_vtol_model.model.config.vehicle_from_mapping`) and is checked whole
before anything changes: a bad update raises :class:`~modular_vtol_model.errors.ConfigError`
naming the update (``formation update v5``), the field and the problem, and the
formation stays as it was. The version must grow: an update whose version is not above
the current one is stale (:class:`StaleUpdate`).

>>> from modular_vtol_model.model.generate import PROTOTYPE_MODULE, ring
>>> flying = FlightFormation(ring(PROTOTYPE_MODULE, 3, 0.7))
>>> loaded = apply_update(flying, '{"version": 1, "base": 0, "changes": [{"attach_payload": {"mass": 0.5}}]}')
>>> loaded.version, loaded.vehicle.payload.mass, round(loaded.vehicle.hover_thrust - flying.vehicle.hover_thrust, 4)
(1, 0.5, 1.6344)
>>> try:
...     apply_update(loaded, formation_message(loaded))   # the same version again
... except StaleUpdate as stale:
...     print(stale)
formation update v1: stale: version 1 is not above the current version 1
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from modular_vtol_model.analysis.failures import ACTUATOR_NAMES, INPUTS_PER_MODULE
from modular_vtol_model.errors import ConfigError
from modular_vtol_model.model.config import vehicle_from_mapping, vehicle_to_mapping
from modular_vtol_model.model.vehicle import Vehicle

#: Longest formation update accepted (characters): a 1000-module vehicle file is ~100 kB.
MAX_UPDATE_LENGTH = 1_000_000

#: The keys of the whole-formation form and of the change-set form.
_WHOLE_KEYS = {'version', 'vehicle', 'failed_modules', 'stuck_actuators'}
_CHANGE_KEYS = {'version', 'base', 'changes'}

#: The changes a change set may hold.
CHANGES = (
    'attach_payload',
    'detach_payload',
    'add_module',
    'remove_module',
    'fail_module',
    'recover_module',
    'stick_actuator',
    'free_actuator',
)
#: The changes that edit the vehicle itself (the others only its failures).
_VEHICLE_CHANGES = frozenset({'attach_payload', 'detach_payload', 'add_module', 'remove_module'})


#: The ROS topic (relative to a node's namespace) that carries these updates as
#: std_msgs/String, named here so that readers of bags need no ROS import.
FORMATION_UPDATE = 'formation_update'


class StaleUpdate(ConfigError):
    """An update whose version is not above the formation's (a repeat or out of order)."""


@dataclass(frozen=True)
class StuckActuator:
    """One input held at ``value`` (N for the thrust, rad for a vane) whatever is commanded."""

    module: int
    actuator: int
    value: float

    @property
    def name(self) -> str:
        """``vane_x`` etc. (:data:`~modular_vtol_model.analysis.failures.ACTUATOR_NAMES`)."""
        return ACTUATOR_NAMES[self.actuator]


@dataclass(frozen=True)
class FlightFormation:
    """The formation a graph flies (see the module docstring).

    Attributes:
        vehicle: modules and payload.
        failed_modules: modules whose fan stopped (sorted).
        stuck: stuck actuators, sorted by (module, actuator).
        version: grows with every update; 0 is the formation a node started with.
    """

    vehicle: Vehicle
    failed_modules: tuple[int, ...] = ()
    stuck: tuple[StuckActuator, ...] = field(default=())
    version: int = 0

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, FlightFormation):
            return NotImplemented
        return (
            self.version == other.version
            and self.failed_modules == other.failed_modules
            and self.stuck == other.stuck
            and vehicle_to_mapping(self.vehicle) == vehicle_to_mapping(other.vehicle)
        )

    __hash__ = None  # type: ignore[assignment]

    def describe(self) -> str:
        """One line: version, modules, payload, failures."""
        vehicle = self.vehicle
        payload = f', payload {vehicle.payload.mass:g} kg' if vehicle.payload is not None else ''
        failed = f", fans stopped: {', '.join(map(str, self.failed_modules))}" if self.failed_modules else ''
        stuck = ''.join(f', module {s.module} {s.name} stuck at {s.value:g}' for s in self.stuck)
        return f'formation v{self.version}: {vehicle.n_modules} modules{payload}{failed}{stuck}'


def formation_message(formation: FlightFormation) -> str:
    """The whole-formation JSON text of ``formation`` (what :func:`apply_update` reads)."""
    return json.dumps(
        {
            'version': formation.version,
            'vehicle': vehicle_to_mapping(formation.vehicle),
            'failed_modules': list(formation.failed_modules),
            'stuck_actuators': [
                {'module': s.module, 'actuator': s.name, 'angle' if s.actuator else 'thrust': s.value}
                for s in formation.stuck
            ],
        },
        allow_nan=False,
    )


def change_message(base: FlightFormation, changes: list[dict[str, Any]], version: int | None = None) -> str:
    """The change-set JSON text applying ``changes`` to ``base`` (version ``base + 1`` by default)."""
    new_version = base.version + 1 if version is None else version
    return json.dumps({'version': new_version, 'base': base.version, 'changes': changes}, allow_nan=False)


def apply_update(current: FlightFormation, text: str) -> FlightFormation:
    """The formation after the update ``text`` (either form of the module docstring).

    Raises:
        ConfigError: the update is not valid JSON, has unknown keys or changes, or leads
            to a vehicle the loader refuses (named ``formation update vN``, with the field).
        StaleUpdate: its version is not above ``current.version``.
    """
    if not isinstance(text, str) or len(text) > MAX_UPDATE_LENGTH:
        raise ConfigError(
            'formation update', '<text>', f'must be a JSON text of at most {MAX_UPDATE_LENGTH} characters'
        )
    try:
        data = json.loads(text, parse_constant=_refuse_constant)
    except (ValueError, RecursionError) as exc:
        raise ConfigError('formation update', '<text>', f'not valid JSON ({exc})') from None
    if not isinstance(data, dict):
        raise ConfigError('formation update', '<root>', 'must be a JSON object')
    version = _integer(data.get('version'), 'formation update', 'version')
    source = f'formation update v{version}'
    if version <= current.version:
        raise StaleUpdate(source, 'stale', f'version {version} is not above the current version {current.version}')
    if 'changes' in data:
        _no_unknown(data, _CHANGE_KEYS, source)
        base = _integer(data.get('base'), source, 'base')
        if base != current.version:
            raise ConfigError(
                source, 'base', f'changes version {base}, but this formation is version {current.version}'
            )
        if not isinstance(data['changes'], list):
            raise ConfigError(source, 'changes', 'must be a list')
        edit = _Edit.of(current)
        for index, change in enumerate(data['changes']):
            edit.apply(change, source, f'changes[{index}]')
        return edit.formation(source, version)
    _no_unknown(data, _WHOLE_KEYS, source)
    if 'vehicle' not in data:
        raise ConfigError(source, 'vehicle', "missing (an update holds 'vehicle' or 'changes')")
    vehicle = vehicle_from_mapping(data['vehicle'], source)
    edit = _Edit(data['vehicle'], set(), {}, vehicle)
    for index, module in enumerate(_list(data.get('failed_modules', []), source, 'failed_modules')):
        edit.apply({'fail_module': module}, source, f'failed_modules[{index}]')
    for index, stuck in enumerate(_list(data.get('stuck_actuators', []), source, 'stuck_actuators')):
        edit.apply({'stick_actuator': stuck}, source, f'stuck_actuators[{index}]')
    return edit.formation(source, version)


@dataclass
class _Edit:
    """A formation being changed: the vehicle mapping and the failures, checked at the end;
    ``loaded`` is the vehicle the mapping describes, until a change edits the mapping (it
    is then loaded again, once, at the end)."""

    vehicle: dict[str, Any]
    failed: set[int]
    stuck: dict[tuple[int, int], float]
    loaded: Vehicle | None = None

    @classmethod
    def of(cls, formation: FlightFormation) -> _Edit:
        stuck = {(s.module, s.actuator): s.value for s in formation.stuck}
        return cls(vehicle_to_mapping(formation.vehicle), set(formation.failed_modules), stuck, formation.vehicle)

    @property
    def n_modules(self) -> int:
        return len(self.vehicle['modules'])

    def apply(self, change: Any, source: str, where: str) -> None:
        if not isinstance(change, dict) or len(change) != 1:
            raise ConfigError(source, where, f"must be an object with one key, one of {', '.join(CHANGES)}")
        ((kind, value),) = change.items()
        if kind not in CHANGES:
            raise ConfigError(source, where, f"unknown change '{kind}' (one of {', '.join(CHANGES)})")
        where = f'{where}.{kind}'
        if kind in _VEHICLE_CHANGES:
            self.loaded = None
        if kind == 'attach_payload':
            self.vehicle['payload'] = value
        elif kind == 'detach_payload':
            self.vehicle.pop('payload', None)
        elif kind == 'add_module':
            self.vehicle['modules'] = [*self.vehicle['modules'], value]
        elif kind == 'remove_module':
            index = self._module(value, source, where)
            if self.n_modules == 1:
                raise ConfigError(source, where, 'cannot remove the last module')
            del self.vehicle['modules'][index]
            self.failed = {i - (i > index) for i in self.failed if i != index}
            self.stuck = {(i - (i > index), j): v for (i, j), v in self.stuck.items() if i != index}
        elif kind in ('fail_module', 'recover_module'):
            index = self._module(value, source, where)
            if kind == 'fail_module':
                self.failed.add(index)
            else:
                self.failed.discard(index)
        else:
            if not isinstance(value, dict):
                raise ConfigError(source, where, "must be {'module': I, 'actuator': NAME, ...}")
            entry: dict[str, Any] = value
            index = self._module(entry.get('module'), source, f'{where}.module')
            actuator = _actuator(entry.get('actuator'), source, f'{where}.actuator')
            if kind == 'free_actuator':
                _no_unknown(entry, {'module', 'actuator'}, source, f'{where}.')
                self.stuck.pop((index, actuator), None)
            else:
                quantity = 'thrust' if actuator == 0 else 'angle'
                _no_unknown(entry, {'module', 'actuator', quantity}, source, f'{where}.')
                held = entry.get(quantity)
                if isinstance(held, bool) or not isinstance(held, (int, float)) or not math.isfinite(held):
                    raise ConfigError(source, f'{where}.{quantity}', f'must be a finite number, got {held!r}')
                self.stuck[(index, actuator)] = float(held)

    def formation(self, source: str, version: int) -> FlightFormation:
        vehicle = self.loaded if self.loaded is not None else vehicle_from_mapping(self.vehicle, source)
        limit = vehicle.module.vane_limit
        for (i, j), value in self.stuck.items():
            if j > 0 and abs(value) > limit:
                raise ConfigError(
                    source, f'module {i} {ACTUATOR_NAMES[j]}', f'stuck at {value:g} rad, beyond +/-{limit:g}'
                )
            if j == 0 and value < 0:
                raise ConfigError(source, f'module {i} thrust', f'stuck at {value:g} N, below 0')
        if len(self.failed) == vehicle.n_modules:
            raise ConfigError(source, 'failed_modules', 'every fan stopped: nothing left to fly with')
        stuck = tuple(StuckActuator(i, j, v) for (i, j), v in sorted(self.stuck.items()) if i not in self.failed)
        return FlightFormation(vehicle, tuple(sorted(self.failed)), stuck, version)

    def _module(self, value: Any, source: str, where: str) -> int:
        index = _integer(value, source, where)
        if not 0 <= index < self.n_modules:
            raise ConfigError(source, where, f'module {index} out of range 0..{self.n_modules - 1}')
        return index


def _refuse_constant(name: str) -> float:
    raise ValueError(f'{name} is not a number a formation can hold')


def _integer(value: Any, source: str, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(source, where, f'must be an integer, got {value!r}')
    return int(value)


def _list(value: Any, source: str, where: str) -> list[Any]:
    if not isinstance(value, list):
        raise ConfigError(source, where, f'must be a list, got {type(value).__name__}')
    return value


def _actuator(value: Any, source: str, where: str) -> int:
    if value in ACTUATOR_NAMES:
        return ACTUATOR_NAMES.index(value)
    if isinstance(value, int) and not isinstance(value, bool) and 0 <= value < INPUTS_PER_MODULE:
        return int(value)
    raise ConfigError(source, where, f"must be one of {', '.join(ACTUATOR_NAMES)}, got {value!r}")


def _no_unknown(data: Mapping[str, Any], allowed: set[str], source: str, prefix: str = '') -> None:
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise ConfigError(source, f'{prefix}{unknown[0]}', f"unknown key (allowed: {', '.join(sorted(allowed))})")

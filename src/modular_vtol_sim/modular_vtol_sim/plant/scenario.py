"""Scenario files: what to simulate around a vehicle (setpoint, disturbances, payload, actuators).

Loaded only through :func:`load_scenario`, from a path or the bare name of a shipped
scenario (``reconfigure``: ``config/scenarios/reconfigure.yaml`` of this package's share
directory, :func:`scenario_path`); problems raise
:class:`~modular_vtol_model.errors.ConfigError` naming the file, the field and what is
wrong, like the vehicle loader. Schema (SI units, the paper's frames; every key
optional)::

    name: lateral_step
    vehicle: ring8.yaml                 # the vehicle it is written for (see below)
    duration: 12.0                      # s
    time_step: 0.001                    # s, plant step of eq. (9)
    mode: auto                          # auto | fa | vt (see control.select_mode)
    setpoint: {position: [0, 0, -1], yaw: 0.0}          # world NED (m), rad
    initial:                            # default: at rest at the setpoint
      position: [0, 0, -1]              # world NED (m)
      velocity: [0, 0, 0]               # world NED (m/s)
      attitude: [0, 0, 0]               # roll, pitch, yaw (rad), ZYX, body FRD -> NED
      angular_velocity: [0, 0, 0]       # body FRD (rad/s)
    payload: {mass: 0.5, position: [0, 0, 0.2]}          # kg, structure frame FRD (m)
    actuators: {thrust_time_constant: 0.02, vane_rate_limit: 10.0}   # s, rad/s
    ground: {enabled: true, height: 0.0}                 # plane z = height, NED (m)
    divergence_threshold: 5.0           # m of position error that counts as diverged
    disturbances:                       # force: world NED (N); torque: body FRD (N m)
      - {type: constant, force: [0, 0, 0], torque: [0, 0, 0]}
      - {type: step, force: [0, 1, 0], start: 2.0, end: 8.0}           # end optional
      - {type: sinusoid, force: [0.5, 0, 0], frequency: 0.5, phase: 0.0, start: 0, end: 10}
      - {type: gust, force_std: [0.3, 0.3, 0.1], torque_std: [0, 0, 0],
         force_mean: [0, 0, 0], torque_mean: [0, 0, 0], corner_frequency: 0.5, seed: 7}
    events:                             # in time order (s of plant time); one change each
      - {time: 3.0, attach_payload: {mass: 0.5, position: [0.05, 0, 0]}}   # kg, structure FRD (m), at rest; none yet
      - {time: 4.0, dock_module: {position: [1.4, 0, 0], yaw: 0.0}}        # structure FRD (m), rad; the last module
      - {time: 5.0, undock_module: 2}                                      # those after it renumbered
      - {time: 6.0, detach_payload: true}
      - {time: 7.0, stop_fan: 1}                                           # T = 0, vanes make nothing
      - {time: 8.0, stick_vane: {module: 0, vane: vane_x, angle: 0.1}}     # vane_x | vane_y | vane_z, rad
    informed: false                     # tell the controller and allocator of each event at its time

``vehicle`` names the vehicle file the scenario is written for: a file of the shipped
vehicles (``config/vehicles`` of ``modular_vtol_model``'s share directory) or a
``package://`` URL. It must exist; its content is the vehicle loader's to check. A
command flies it unless given a vehicle of its own (``--config``), and planar3 when
neither names one (:meth:`Scenario.vehicle_path`).

Each event happens in the plant at the first step boundary at or after its time
(:mod:`modular_vtol_sim.plant.events`); module indices are those of the vehicle flown at
that time. Whether the events fit the vehicle (indices, a payload to let go, vane limits,
a module left to fly) is checked when the plant is made (:meth:`Scenario.formations`).
Without ``informed`` the controller and the allocator learn of an event only as an
estimator or a fault detector would; with it the headless loop gives them each event's
formation update at its time (:func:`~modular_vtol_sim.loop.closed_loop.run_closed_loop`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from modular_vtol_allocator.control.controller import AUTO_MODE, ControlMode, PoseSetpoint
from modular_vtol_model.errors import ConfigError
from modular_vtol_model.model.config import payload_from_mapping
from modular_vtol_model.model.frames import rotation_from_euler
from modular_vtol_model.model.paths import PACKAGE_SCHEME, is_package_url, resolve_path, shipped_file, shipped_files
from modular_vtol_model.model.reconfiguration import FlightFormation, apply_update, change_message
from modular_vtol_model.model.state import RigidBodyState
from modular_vtol_model.model.vehicle import Payload, Vehicle
from modular_vtol_model.model.yaml_fields import mapping, no_unknown, number, read_yaml_file, type_name, vector3
from modular_vtol_sim.plant.actuators import ActuatorOptions
from modular_vtol_sim.plant.disturbances import (
    ConstantDisturbance,
    Disturbance,
    DisturbanceSet,
    GustDisturbance,
    SinusoidDisturbance,
    StepDisturbance,
)
from modular_vtol_sim.plant.dynamics import DEFAULT_TIME_STEP, GroundPlane, Plant
from modular_vtol_sim.plant.events import (
    EVENT_NAMES,
    VANE_NAMES,
    AttachPayload,
    DetachPayload,
    DockModule,
    PlantEvent,
    ScheduledEvent,
    StickVane,
    StopFan,
    UndockModule,
)

#: Default length of a run (s).
DEFAULT_DURATION = 10.0
#: Default position error (m) beyond which a run counts as diverged: far outside any
#: hover transient of the shipped vehicles, well before numbers blow up.
DEFAULT_DIVERGENCE_THRESHOLD = 5.0
#: Default setpoint: 1 m above the origin (NED z = -1).
DEFAULT_SETPOINT = (0.0, 0.0, -1.0)
#: The package whose share directory holds the shipped scenarios, and the folder there.
SCENARIO_PACKAGE = 'modular_vtol_sim'
SCENARIO_FOLDER = 'config/scenarios'
#: Where a scenario's ``vehicle`` file name is looked up: the shipped vehicles.
VEHICLE_PACKAGE = 'modular_vtol_model'
VEHICLE_FOLDER = 'config/vehicles'
SHIPPED_VEHICLES = f'{PACKAGE_SCHEME}{VEHICLE_PACKAGE}/{VEHICLE_FOLDER}/'
#: The vehicle flown when neither the command nor the scenario names one.
DEFAULT_VEHICLE = 'planar3.yaml'

_TOP_KEYS = {
    'name', 'vehicle', 'duration', 'time_step', 'mode', 'setpoint', 'initial', 'payload', 'actuators', 'ground',
    'divergence_threshold', 'disturbances', 'events', 'informed',
}  # fmt: skip
_SETPOINT_KEYS = {'position', 'yaw'}
_INITIAL_KEYS = {'position', 'velocity', 'attitude', 'angular_velocity'}
_ACTUATOR_KEYS = {'thrust_time_constant', 'vane_rate_limit'}
_GROUND_KEYS = {'enabled', 'height'}
_WINDOW = {'start', 'end'}
_DISTURBANCE_KEYS: dict[str, set[str]] = {
    'constant': {'force', 'torque'},
    'step': {'force', 'torque'} | _WINDOW,
    'sinusoid': {'force', 'torque', 'frequency', 'phase'} | _WINDOW,
    'gust': {'force_std', 'torque_std', 'force_mean', 'torque_mean', 'corner_frequency', 'seed'} | _WINDOW,
}
_DOCK_KEYS = {'position', 'yaw'}
_STICK_KEYS = {'module', 'vane', 'angle'}


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario (see the module docstring for the file form).

    Attributes:
        name: label.
        duration: s.
        time_step: plant step (s).
        mode: ``auto``, ``fa`` or ``vt``.
        setpoint: pose to hold (world NED, level with a yaw).
        initial_state: plant state at t = 0.
        disturbances: f_d (world NED), tau_d (body FRD) schedule.
        payload: replaces the vehicle's payload when set.
        actuators: thrust lag and vane rate limit.
        ground: optional ground plane.
        divergence_threshold: m.
        events: what happens to the vehicle in flight, in time order.
        informed: the headless loop tells the controller and allocator of each event.
        vehicle_file: the vehicle file it is written for, None if it names none.
        source: file it came from.
    """

    name: str = 'scenario'
    duration: float = DEFAULT_DURATION
    time_step: float = DEFAULT_TIME_STEP
    mode: str = AUTO_MODE
    setpoint: PoseSetpoint = field(default_factory=lambda: PoseSetpoint.level(DEFAULT_SETPOINT))
    initial_state: RigidBodyState = field(default_factory=lambda: RigidBodyState.at_rest(DEFAULT_SETPOINT))
    disturbances: tuple[Disturbance, ...] = ()
    payload: Payload | None = None
    actuators: ActuatorOptions = field(default_factory=ActuatorOptions)
    ground: GroundPlane | None = None
    divergence_threshold: float = DEFAULT_DIVERGENCE_THRESHOLD
    events: tuple[ScheduledEvent, ...] = ()
    informed: bool = False
    vehicle_file: Path | None = None
    source: str = '<default>'

    def vehicle_path(self, override: str | Path | None = None) -> Path:
        """The vehicle file to fly this scenario with: ``override`` (a command's
        ``--config``; a path or a ``package://`` URL), else :attr:`vehicle_file`, else the
        shipped :data:`DEFAULT_VEHICLE`.

        Raises:
            ConfigError: a package URL that names no file (field ``<file>``).
        """
        if override is not None:
            return resolve_path(override)
        return self.vehicle_file or resolve_path(SHIPPED_VEHICLES + DEFAULT_VEHICLE)

    def vehicle_for(self, vehicle: Vehicle) -> Vehicle:
        """``vehicle`` carrying this scenario's payload (unchanged if it has none).

        The controller and allocator should use this vehicle too, so that T_hov and the
        limits they assume are those of the plant.
        """
        return vehicle if self.payload is None else vehicle.with_payload(self.payload)

    def make_plant(self, vehicle: Vehicle, dt: float | None = None) -> Plant:
        """The plant of this scenario for ``vehicle`` (payload applied), step ``dt`` or
        :attr:`time_step`, with the events (checked first: :meth:`formations`)."""
        return self.plant_of(self.vehicle_for(vehicle), dt)

    def plant_of(self, loaded: Vehicle, dt: float | None = None) -> Plant:
        """:meth:`make_plant` for ``loaded``, a vehicle :meth:`vehicle_for` made (the
        payload already applied, so that the caller can share it)."""
        self._formations_of(loaded)
        return Plant(
            loaded,
            dt=self.time_step if dt is None else dt,
            actuators=self.actuators,
            disturbances=DisturbanceSet(self.disturbances),
            ground=self.ground,
            initial_state=self.initial_state,
            events=self.events,
        )

    def formations(self, vehicle: Vehicle) -> tuple[FlightFormation, ...]:
        """The formation flown after each event, for ``vehicle`` (payload applied): the
        formation updates of :mod:`modular_vtol_model.model.reconfiguration` (versions 1,
        2, ...), through the one vehicle loader.

        Raises:
            ConfigError: an event the vehicle flown at its time cannot take (a module
                out of range, a second payload, none to let go, a vane angle beyond the
                limit, no module or no fan left), naming this file and ``events[k]``.
        """
        return self._formations_of(self.vehicle_for(vehicle))

    def _formations_of(self, loaded: Vehicle) -> tuple[FlightFormation, ...]:
        """:meth:`formations` for ``loaded``, the vehicle with this scenario's payload."""
        if not self.events:
            return ()
        formation = FlightFormation(loaded)
        after = []
        for k, scheduled in enumerate(self.events):
            event, where = scheduled.event, f'events[{k}].{scheduled.event.name}'
            payload = formation.vehicle.payload
            if isinstance(event, AttachPayload) and payload is not None:
                raise ConfigError(self.source, where, f'the vehicle carries a payload ({payload.mass:g} kg) already')
            if isinstance(event, DetachPayload) and payload is None:
                raise ConfigError(self.source, where, 'the vehicle carries no payload to let go')
            change = event.formation_change
            try:
                formation = apply_update(formation, change_message(formation, [change]))
            except ConfigError as exc:  # named as a formation update: name the event, and what of it
                (kind,) = change
                detail = exc.field.removeprefix('changes[0]').removeprefix(f'.{kind}').lstrip('.')
                raise ConfigError(self.source, f'{where} ({detail})' if detail else where, exc.problem) from None
            after.append(formation)
        return tuple(after)


def scenario_path(name: str | Path) -> Path:
    """The scenario file ``name`` names: a path, a ``package://`` URL, or the bare name of
    a shipped scenario (no folder, no suffix, not an existing path), e.g. ``reconfigure``.

    >>> scenario_path('reconfigure').parent.name, scenario_path('my/own.yaml')
    ('scenarios', PosixPath('my/own.yaml'))

    Raises:
        ConfigError: field ``<file>``: a bare name of no shipped scenario (the message lists
            them), or a package URL that names no file.
    """
    return shipped_file(name, SCENARIO_PACKAGE, SCENARIO_FOLDER, 'scenario')


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file, given as :func:`scenario_path` takes it.

    Raises:
        ConfigError: missing/unreadable file (or an unknown shipped name), bad YAML,
            unknown key, wrong type, non-finite or out-of-range value, a ``vehicle`` file
            that is not there.
    """
    resolved = scenario_path(path)
    data = read_yaml_file(resolved)
    return scenario_from_mapping({} if data is None else data, source=str(resolved), default_name=resolved.stem)


def scenario_from_mapping(data: Any, source: str = '<mapping>', default_name: str = 'scenario') -> Scenario:
    """Validate an already parsed scenario (same schema as the file)."""
    top = mapping(data, source, '<root>')
    no_unknown(top, _TOP_KEYS, source, '')
    name = top.get('name', default_name)
    if not isinstance(name, str):
        raise ConfigError(source, 'name', f'must be a string, got {type_name(name)}')
    vehicle_file = _vehicle_file(top['vehicle'], source) if 'vehicle' in top else None
    duration = number(top.get('duration', DEFAULT_DURATION), source, 'duration', positive=True)
    time_step = number(top.get('time_step', DEFAULT_TIME_STEP), source, 'time_step', positive=True)
    if time_step > duration:
        raise ConfigError(source, 'time_step', f'must not exceed duration ({duration:g} s)')
    mode = top.get('mode', AUTO_MODE)
    if mode not in (AUTO_MODE, *(m.value for m in ControlMode)):
        raise ConfigError(source, 'mode', f'must be auto, fa or vt, got {mode!r}')
    setpoint = _setpoint(top.get('setpoint', {}), source)
    initial = _initial(top.get('initial', {}), setpoint, source)
    payload = payload_from_mapping(top['payload'], source) if top.get('payload') is not None else None
    actuators = _actuators(top.get('actuators', {}), source)
    ground = _ground(top.get('ground'), source)
    threshold = number(
        top.get('divergence_threshold', DEFAULT_DIVERGENCE_THRESHOLD), source, 'divergence_threshold', positive=True
    )
    disturbances = _disturbances(top.get('disturbances', []), source)
    events = _events(top.get('events', []), source)
    informed = top.get('informed', False)
    if not isinstance(informed, bool):
        raise ConfigError(source, 'informed', f'must be true or false, got {type_name(informed)}')
    return Scenario(
        name=name, duration=duration, time_step=time_step, mode=mode, setpoint=setpoint, initial_state=initial,
        disturbances=disturbances, payload=payload, actuators=actuators, ground=ground,
        divergence_threshold=threshold, events=events, informed=informed, vehicle_file=vehicle_file,
        source=source,
    )  # fmt: skip


# ----- sections ------------------------------------------------------------------------
def _vehicle_file(value: Any, source: str) -> Path:
    """The file of the ``vehicle`` key: a name among the shipped vehicles or a package URL."""
    if not isinstance(value, str) or not value.strip():
        raise ConfigError(
            source, 'vehicle', f'must be a file name of the shipped vehicles or a package:// URL, got {value!r}'
        )
    if not is_package_url(value) and Path(value).name != value:
        raise ConfigError(
            source, 'vehicle', f'{value}: must be a file name of the shipped vehicles or a package:// URL, not a path'
        )
    try:
        return resolve_path(value if is_package_url(value) else SHIPPED_VEHICLES + value)
    except ConfigError as exc:  # named as the URL: name this file and key instead
        names = ', '.join(p.name for p in shipped_files(VEHICLE_PACKAGE, VEHICLE_FOLDER).values())
        shipped = '' if is_package_url(value) else f' (shipped: {names})'
        raise ConfigError(source, 'vehicle', f'{value}: {exc.problem}{shipped}') from None


def _setpoint(value: Any, source: str) -> PoseSetpoint:
    data = mapping(value, source, 'setpoint')
    no_unknown(data, _SETPOINT_KEYS, source, 'setpoint.')
    position = vector3(data.get('position', list(DEFAULT_SETPOINT)), source, 'setpoint.position')
    yaw = number(data.get('yaw', 0.0), source, 'setpoint.yaw')
    return PoseSetpoint.level(position, yaw)


def _initial(value: Any, setpoint: PoseSetpoint, source: str) -> RigidBodyState:
    data = mapping(value, source, 'initial')
    no_unknown(data, _INITIAL_KEYS, source, 'initial.')
    position = vector3(data['position'], source, 'initial.position') if 'position' in data else setpoint.position.copy()
    velocity = vector3(data.get('velocity', [0.0, 0.0, 0.0]), source, 'initial.velocity')
    if 'attitude' in data:
        roll, pitch, yaw = vector3(data['attitude'], source, 'initial.attitude')
        rotation = rotation_from_euler(roll, pitch, yaw)
    else:
        rotation = setpoint.rotation.copy()
    rates = vector3(data.get('angular_velocity', [0.0, 0.0, 0.0]), source, 'initial.angular_velocity')
    return RigidBodyState(position=position, velocity=velocity, rotation=rotation, angular_velocity=rates)


def _actuators(value: Any, source: str) -> ActuatorOptions:
    data = mapping(value, source, 'actuators')
    no_unknown(data, _ACTUATOR_KEYS, source, 'actuators.')
    tau = number(data.get('thrust_time_constant', 0.0), source, 'actuators.thrust_time_constant', non_negative=True)
    rate = data.get('vane_rate_limit')
    limit = math.inf if rate is None else number(rate, source, 'actuators.vane_rate_limit', positive=True)
    return ActuatorOptions(thrust_time_constant=tau, vane_rate_limit=limit)


def _ground(value: Any, source: str) -> GroundPlane | None:
    if value is None or value is False:
        return None
    if value is True:
        return GroundPlane()
    data = mapping(value, source, 'ground')
    no_unknown(data, _GROUND_KEYS, source, 'ground.')
    enabled = data.get('enabled', True)
    if not isinstance(enabled, bool):
        raise ConfigError(source, 'ground.enabled', f'must be true or false, got {type_name(enabled)}')
    height = number(data.get('height', 0.0), source, 'ground.height')
    return GroundPlane(height) if enabled else None


def _disturbances(value: Any, source: str) -> tuple[Disturbance, ...]:
    if value is None:
        return ()
    if not isinstance(value, list):
        raise ConfigError(source, 'disturbances', f'must be a list, got {type_name(value)}')
    return tuple(_disturbance(entry, source, f'disturbances[{k}]') for k, entry in enumerate(value))


def _disturbance(value: Any, source: str, where: str) -> Disturbance:
    data = mapping(value, source, where)
    kind = data.get('type')
    if kind not in _DISTURBANCE_KEYS:
        known = ', '.join(sorted(_DISTURBANCE_KEYS))
        raise ConfigError(source, f'{where}.type', f'must be one of {known}, got {kind!r}')
    no_unknown(data, _DISTURBANCE_KEYS[kind] | {'type'}, source, f'{where}.')

    def vec(key: str) -> tuple[float, float, float]:
        v = vector3(data.get(key, [0.0, 0.0, 0.0]), source, f'{where}.{key}')
        return (float(v[0]), float(v[1]), float(v[2]))

    window: dict[str, float] = {}
    if kind != 'constant':
        start = number(data.get('start', 0.0), source, f'{where}.start', non_negative=True)
        end = math.inf if data.get('end') is None else number(data['end'], source, f'{where}.end')
        if not end > start:
            raise ConfigError(source, f'{where}.end', f'must be after start ({start:g} s), got {end:g}')
        window = {'start': start, 'end': end}
    if kind == 'constant':
        return ConstantDisturbance(force=vec('force'), torque=vec('torque'))
    if kind == 'step':
        return StepDisturbance(force=vec('force'), torque=vec('torque'), **window)
    if kind == 'sinusoid':
        if 'frequency' not in data:
            raise ConfigError(source, f'{where}.frequency', 'missing (required for a sinusoid)')
        frequency = number(data['frequency'], source, f'{where}.frequency', positive=True)
        phase = number(data.get('phase', 0.0), source, f'{where}.phase')
        return SinusoidDisturbance(force=vec('force'), torque=vec('torque'), frequency=frequency, phase=phase, **window)
    force_std, torque_std = vec('force_std'), vec('torque_std')
    for key, std in (('force_std', force_std), ('torque_std', torque_std)):
        if min(std) < 0:
            raise ConfigError(source, f'{where}.{key}', 'must be >= 0 on every axis')
    corner = number(data.get('corner_frequency', 0.5), source, f'{where}.corner_frequency', positive=True)
    seed = data.get('seed', 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(source, f'{where}.seed', f'must be an integer >= 0, got {seed!r}')
    return GustDisturbance(
        force_std=force_std, torque_std=torque_std, force_mean=vec('force_mean'), torque_mean=vec('torque_mean'),
        corner_frequency=corner, seed=seed, **window,
    )  # fmt: skip


def _events(value: Any, source: str) -> tuple[ScheduledEvent, ...]:
    if value is None:
        return ()
    if not isinstance(value, list):
        raise ConfigError(source, 'events', f'must be a list, got {type_name(value)}')
    events: list[ScheduledEvent] = []
    for k, entry in enumerate(value):
        where = f'events[{k}]'
        data = mapping(entry, source, where)
        if 'time' not in data:
            raise ConfigError(source, f'{where}.time', 'missing (required)')
        time = number(data['time'], source, f'{where}.time', non_negative=True)
        if events and time < events[-1].time:
            raise ConfigError(source, f'{where}.time', f'{time:g} s is before the event above ({events[-1].time:g} s)')
        kinds = [key for key in data if key != 'time']
        for key in kinds:
            if key not in EVENT_NAMES:
                raise ConfigError(source, f'{where}.{key}', f"unknown event (known: {', '.join(EVENT_NAMES)})")
        if len(kinds) != 1:
            raise ConfigError(source, where, f"must hold time and one event of {', '.join(EVENT_NAMES)}")
        events.append(ScheduledEvent(time, _event(kinds[0], data[kinds[0]], source, f'{where}.{kinds[0]}')))
    return tuple(events)


def _event(kind: str, value: Any, source: str, where: str) -> PlantEvent:
    if kind == AttachPayload.name:
        try:
            return AttachPayload(payload_from_mapping(value, source))
        except ConfigError as exc:  # named as the payload section: name the event instead
            raise ConfigError(source, where + exc.field.removeprefix('payload'), exc.problem) from None
    if kind == DetachPayload.name:
        if value is not True:
            raise ConfigError(source, where, f'must be true, got {value!r}')
        return DetachPayload()
    if kind == DockModule.name:
        data = mapping(value, source, where)
        no_unknown(data, _DOCK_KEYS, source, f'{where}.')
        if 'position' not in data:
            raise ConfigError(source, f'{where}.position', 'missing (required)')
        position = vector3(data['position'], source, f'{where}.position')
        return DockModule(position, number(data.get('yaw', 0.0), source, f'{where}.yaw'))
    if kind == UndockModule.name:
        return UndockModule(_index(value, source, where))
    if kind == StopFan.name:
        return StopFan(_index(value, source, where))
    data = mapping(value, source, where)
    no_unknown(data, _STICK_KEYS, source, f'{where}.')
    for key in sorted(_STICK_KEYS):
        if key not in data:
            raise ConfigError(source, f'{where}.{key}', 'missing (required)')
    if data['vane'] not in VANE_NAMES:
        raise ConfigError(source, f'{where}.vane', f"must be one of {', '.join(VANE_NAMES)}, got {data['vane']!r}")
    module = _index(data['module'], source, f'{where}.module')
    angle = number(data['angle'], source, f'{where}.angle')
    return StickVane(module, 1 + VANE_NAMES.index(data['vane']), angle)


def _index(value: Any, source: str, where: str) -> int:
    """A module index: an integer >= 0 (the vehicle gives the upper end, :meth:`Scenario.formations`)."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ConfigError(source, where, f'must be a module index (an integer >= 0), got {value!r}')
    return value

"""The one loader of vehicle files: YAML -> validated :class:`Vehicle`.

Every node, command, test and benchmark loads vehicles through :func:`load_vehicle`.
Problems raise :class:`ConfigError` naming the file, the field and what is wrong.

Schema (SI units, the paper's frames; see README "Vehicle files")::

    name: planar3                       # optional label
    gravity: 9.80665                    # optional, m/s^2
    module:
      mass: 1.5                         # kg
      thrust_range: 1.2                 # T_bar, N
      vane_limit: 0.4                   # alpha_bar, rad
      k_lift: 0.204                     # kL, 1/rad
      k_lift_yaw: 0.082                 # kL', m/rad
      cop_offset: 0.1                   # d, m (optional, default 0.1)
      inertia: [0.03, 0.03, 0.02]       # kg m^2, diagonal or 3x3 (optional)
      diameter: 0.4                     # m (optional)
      max_thrust: 16.0                  # N, absolute fan limit (optional; none in the paper)
    modules:                            # one entry per module, either form:
      - {psi: 0.0, r: 0.7, h: 0.0}      #   Definition 1 (rad, m, m)
      - {position: [0, 0, -0.7], yaw: 0.0}   # structure frame FRD (m), rad
    payload:                            # optional
      mass: 0.5                         # kg
      position: [0.0, 0.0, 0.2]         # structure frame FRD, m

Bounds (closed intervals; anything outside is refused, so every derived figure is
finite). They admit every shipped vehicle and any buildable lab vehicle by orders of
magnitude, and refuse what is a typo or a unit mistake:

* lengths, :data:`MAX_DISTANCE` = 100 m: ``|r|``, ``|h|``, ``|position|`` (norm) of
  modules and payload, ``|cop_offset|``, ``diameter`` (>= 1 mm). A 1000-module ring
  without overlapping 0.4 m modules needs r = 64 m; the prototype spans 1.4 m.
* masses: ``module.mass`` in [1 g, 10 t], ``payload.mass`` in (0, 10 t].
* ``thrust_range`` and ``max_thrust`` in [1 mN, 1 MN] (a 10 t module hovers at 98 kN).
* ``vane_limit`` in [1 mrad, pi/2]: a vane turns at most a right angle.
* ``k_lift`` in [1e-4, 10] 1/rad and ``k_lift_yaw`` in [1e-5, 10] m/rad: the
  prototype's 0.204 and 0.082 are mid-range; the lower ends keep the set's generators
  far from underflow.
* ``inertia`` entries at most 1e6 kg m^2 in magnitude (10 t at 10 m), positive definite.
* angles ``psi`` and ``yaw`` within +/-4 pi rad: two turns admit any offset ring and
  refuse degrees typed for radians (beyond 12.6).
* ``gravity`` in [0.1, 100] m/s^2 (the Moon's 1.62 and the Earth's 9.81 inside).
* at most :data:`MAX_MODULES` = 1000 modules: the LP-based analysis (ranks, hover,
  limits) of a 1000-module ring takes seconds; exact attainable-set geometry is computed
  for the sizes of :data:`modular_vtol_model.analysis.attainable.MAX_EXACT_SET_MODULES`.
* ``name`` one printable line of at most :data:`MAX_NAME_LENGTH` characters.

Files are read by :func:`modular_vtol_model.model.yaml_fields.read_yaml_file`, which bounds
size, nesting and alias expansion before parsing and refuses duplicate keys.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from modular_vtol_model.errors import ConfigError, ModelError
from modular_vtol_model.model.frames import yaw_rotation
from modular_vtol_model.model.module import DEFAULT_COP_OFFSET, DEFAULT_DIAMETER, STANDARD_GRAVITY, ModuleParams
from modular_vtol_model.model.paths import is_package_url, resolve_path
from modular_vtol_model.model.vehicle import Payload, Vehicle
from modular_vtol_model.model.yaml_fields import mapping, no_unknown, number, read_yaml_file, type_name, vector3

_TOP_KEYS = {'name', 'gravity', 'module', 'modules', 'payload'}
_MODULE_REQUIRED = ('mass', 'thrust_range', 'vane_limit', 'k_lift', 'k_lift_yaw')
_MODULE_OPTIONAL = ('cop_offset', 'inertia', 'diameter', 'max_thrust')
_DEFINITION1_KEYS = {'psi', 'r', 'h'}
_POSITION_KEYS = {'position', 'yaw'}
_PAYLOAD_KEYS = {'mass', 'position'}

#: Most modules in a vehicle file (see the module docstring).
MAX_MODULES = 1000

#: Largest length (m) anywhere in a vehicle file: positions, r, h, d, diameter.
MAX_DISTANCE = 100.0

#: Largest magnitude of an angle (rad): two turns.
MAX_ANGLE = 4 * math.pi

#: Longest vehicle name (characters): a label for reports and file names.
MAX_NAME_LENGTH = 200

#: Largest magnitude of an inertia entry (kg m^2): 10 t at 10 m.
MAX_INERTIA = 1e6

#: Closed ranges and units of the module's numbers (see the module docstring).
MODULE_BOUNDS: dict[str, tuple[float, float, str]] = {
    'mass': (1e-3, 1e4, 'kg'),
    'thrust_range': (1e-3, 1e6, 'N'),
    'vane_limit': (1e-3, math.pi / 2, 'rad'),
    'k_lift': (1e-4, 10.0, '1/rad'),
    'k_lift_yaw': (1e-5, 10.0, 'm/rad'),
    'cop_offset': (-MAX_DISTANCE, MAX_DISTANCE, 'm'),
    'diameter': (1e-3, MAX_DISTANCE, 'm'),
    'max_thrust': (1e-3, 1e6, 'N'),
}

#: Range of ``gravity`` (m/s^2) and of ``payload.mass`` (kg).
GRAVITY_BOUNDS = (0.1, 100.0)
PAYLOAD_MASS_BOUNDS = (0.0, 1e4)


def load_vehicle(path: str | Path) -> Vehicle:
    """Read and validate a vehicle YAML file.

    Args:
        path: a plain path (relative to the current folder) or a package URL,
            ``package://modular_vtol_model/config/vehicles/planar3.yaml``: a file of an
            installed package's share directory, or of the source checkout in the
            development venv (:mod:`modular_vtol_model.model.paths` says where it looks).
            Errors name the path or the URL as given.

    Raises:
        ConfigError: the file is missing or unreadable (or the URL malformed, its
            package or file not found), is not YAML, or a field is unknown, of the wrong
            type, non-finite or out of range; or the modules violate constraint (5).
    """
    source = str(path)
    if not is_package_url(path):
        return vehicle_from_mapping(read_yaml_file(path), source=source)
    try:
        data = read_yaml_file(resolve_path(path))
    except ConfigError as exc:
        if exc.source == source:
            raise
        raise ConfigError(source, exc.field, exc.problem) from None
    return vehicle_from_mapping(data, source=source)


def vehicle_from_mapping(data: Any, source: str = '<mapping>') -> Vehicle:
    """Validate an already parsed vehicle description (same schema as the file)."""
    top = mapping(data, source, '<root>')
    no_unknown(top, _TOP_KEYS, source, '')
    for key in ('module', 'modules'):
        if key not in top:
            raise ConfigError(source, key, 'missing (required)')
    name = top['name'] if 'name' in top else Path(source).stem
    if not isinstance(name, str):
        raise ConfigError(source, 'name', f'must be a string, got {type_name(name)}')
    if len(name) > MAX_NAME_LENGTH or not name.isprintable():
        raise ConfigError(source, 'name', f'must be one printable line of at most {MAX_NAME_LENGTH} characters')
    gravity = number(
        top.get('gravity', STANDARD_GRAVITY), source, 'gravity', positive=True, bounds=GRAVITY_BOUNDS, unit='m/s^2'
    )
    module = _module(top['module'], source)
    positions, yaws = _modules(top['modules'], source)
    payload = payload_from_mapping(top['payload'], source) if top.get('payload') is not None else None
    try:
        return Vehicle(module, positions, yaws, payload=payload, gravity=gravity, name=name)
    except ModelError as exc:
        raise ConfigError(source, 'modules', str(exc)) from None


def vehicle_to_mapping(vehicle: Vehicle) -> dict[str, Any]:
    """The file form of ``vehicle`` (modules as structure-frame positions and yaws)."""
    m = vehicle.module
    data: dict[str, Any] = {
        'name': vehicle.name,
        'gravity': float(vehicle.gravity),
        'module': {
            'mass': m.mass,
            'thrust_range': m.thrust_range,
            'vane_limit': m.vane_limit,
            'k_lift': m.k_lift,
            'k_lift_yaw': m.k_lift_yaw,
            'cop_offset': m.cop_offset,
            'inertia': np.asarray(m.inertia).tolist(),
            'diameter': m.diameter,
            **({} if m.max_thrust is None else {'max_thrust': m.max_thrust}),
        },
        'modules': [
            {'position': [round(float(c), 12) for c in p], 'yaw': round(float(y), 12)}
            for p, y in zip(vehicle.positions, vehicle.yaws, strict=False)
        ],
    }
    if vehicle.payload is not None:
        data['payload'] = {
            'mass': float(vehicle.payload.mass),
            'position': np.asarray(vehicle.payload.position, dtype=float).tolist(),
        }
    return data


def save_vehicle(vehicle: Vehicle, path: str | Path) -> None:
    """Write ``vehicle`` as a YAML file that :func:`load_vehicle` reads back."""
    Path(path).write_text(yaml.safe_dump(vehicle_to_mapping(vehicle), sort_keys=False), encoding='utf-8')


# ----- sections ------------------------------------------------------------------------
def _module(value: Any, source: str) -> ModuleParams:
    data = mapping(value, source, 'module')
    no_unknown(data, set(_MODULE_REQUIRED) | set(_MODULE_OPTIONAL), source, 'module.')
    for key in _MODULE_REQUIRED:
        if key not in data:
            raise ConfigError(source, f'module.{key}', 'missing (required)')
    values = {key: _module_number(data[key], source, key) for key in _MODULE_REQUIRED}
    cop_offset = _module_number(data.get('cop_offset', DEFAULT_COP_OFFSET), source, 'cop_offset')
    diameter = _module_number(data.get('diameter', DEFAULT_DIAMETER), source, 'diameter')
    kwargs: dict[str, Any] = {}
    if 'inertia' in data:
        kwargs['inertia'] = _inertia(data['inertia'], source)
    if data.get('max_thrust') is not None:
        kwargs['max_thrust'] = _module_number(data['max_thrust'], source, 'max_thrust')
    return ModuleParams(
        mass=values['mass'],
        thrust_range=values['thrust_range'],
        vane_limit=values['vane_limit'],
        k_lift=values['k_lift'],
        k_lift_yaw=values['k_lift_yaw'],
        cop_offset=cop_offset,
        diameter=diameter,
        **kwargs,
    )


def _module_number(value: Any, source: str, key: str) -> float:
    """``module.<key>`` within :data:`MODULE_BOUNDS` (> 0 unless the range admits 0)."""
    low, high, unit = MODULE_BOUNDS[key]
    return number(value, source, f'module.{key}', positive=low > 0, bounds=(low, high), unit=unit)


def _inertia(value: Any, source: str) -> np.ndarray:
    field = 'module.inertia'
    if isinstance(value, (list, tuple)) and len(value) == 3 and all(isinstance(v, (list, tuple)) for v in value):
        rows = [vector3(row, source, f'{field}[{k}]') for k, row in enumerate(value)]
        matrix = np.array(rows)
    elif isinstance(value, (list, tuple)) and len(value) == 3:
        matrix = np.diag(vector3(value, source, field))
    else:
        raise ConfigError(source, field, 'must be 3 principal moments or a 3x3 matrix')
    m = matrix.tolist()  # the checks below run per formation update: plain floats, no numpy calls
    biggest = max(abs(v) for row in m for v in row)
    if biggest > MAX_INERTIA:
        raise ConfigError(source, field, f'entries must be at most {MAX_INERTIA:g} kg m^2 in magnitude')
    # symmetric to np.allclose(matrix, matrix.T, atol=1e-12)
    if any(abs(m[i][j] - m[j][i]) > 1e-12 + 1e-5 * abs(m[j][i]) for i in range(3) for j in range(3)):
        raise ConfigError(source, field, 'must be symmetric')
    # positive definite as np.linalg.eigvalsh sees it (the lower triangle), by Sylvester's
    # criterion on the matrix scaled to entries of at most 1: the leading minors are > 0
    scale = 1.0 / biggest if biggest > 0 else 0.0
    a, d, e, g, h, k = (scale * v for v in (m[0][0], m[1][0], m[1][1], m[2][0], m[2][1], m[2][2]))
    if not (a > 0 and a * e - d * d > 0 and a * (e * k - h * h) - d * (d * k - h * g) + g * (d * h - e * g) > 0):
        raise ConfigError(source, field, 'must be positive definite')
    return matrix


def _modules(value: Any, source: str) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(value, list) or not value:
        raise ConfigError(source, 'modules', f'must be a non-empty list, got {type_name(value)}')
    if len(value) > MAX_MODULES:
        raise ConfigError(source, 'modules', f'{len(value)} modules, at most {MAX_MODULES}')
    positions, yaws = [], []
    for k, entry in enumerate(value):
        field = f'modules[{k}]'
        item = mapping(entry, source, field)
        keys = set(item)
        if keys <= _DEFINITION1_KEYS and keys:
            psi = _angle(item.get('psi', 0.0), source, f'{field}.psi')
            r = number(
                item.get('r', 0.0), source, f'{field}.r', non_negative=True, bounds=(0.0, MAX_DISTANCE), unit='m'
            )
            h = number(item.get('h', 0.0), source, f'{field}.h', bounds=(-MAX_DISTANCE, MAX_DISTANCE), unit='m')
            positions.append(-yaw_rotation(psi) @ np.array([r, 0.0, h]))
            yaws.append(psi)
        elif keys <= _POSITION_KEYS and 'position' in keys:
            positions.append(_position(item['position'], source, f'{field}.position'))
            yaws.append(_angle(item.get('yaw', 0.0), source, f'{field}.yaw'))
        else:
            unknown = sorted(str(key) for key in keys - _DEFINITION1_KEYS - _POSITION_KEYS)
            if unknown:
                raise ConfigError(source, f'{field}.{unknown[0]}', 'unknown key (known: h, position, psi, r, yaw)')
            raise ConfigError(source, field, 'give either psi/r/h (Definition 1) or position/yaw, not both')
    return np.array(positions), np.array(yaws)


def _angle(value: Any, source: str, field: str) -> float:
    """An angle within +/- :data:`MAX_ANGLE` (rad)."""
    return number(value, source, field, bounds=(-MAX_ANGLE, MAX_ANGLE), unit='rad')


def _position(value: Any, source: str, field: str) -> np.ndarray:
    """A structure-frame position (m, (3,)) at most :data:`MAX_DISTANCE` from the origin."""
    position = vector3(value, source, field)
    distance = math.hypot(*position.tolist())
    if distance > MAX_DISTANCE:
        raise ConfigError(source, field, f'must be within {MAX_DISTANCE:g} m of the origin, got {distance:g} m')
    return position


def payload_from_mapping(value: Any, source: str) -> Payload:
    """A ``payload`` section (vehicle and scenario files): mass (kg, in (0, 1e4]), position
    (m, structure frame FRD, default the origin, within :data:`MAX_DISTANCE`)."""
    data = mapping(value, source, 'payload')
    no_unknown(data, _PAYLOAD_KEYS, source, 'payload.')
    if 'mass' not in data:
        raise ConfigError(source, 'payload.mass', 'missing (required)')
    mass = number(data['mass'], source, 'payload.mass', positive=True, bounds=PAYLOAD_MASS_BOUNDS, unit='kg')
    position = _position(data.get('position', [0.0, 0.0, 0.0]), source, 'payload.position')
    return Payload(mass=mass, position=position)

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
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from modular_vtol_model.effectiveness import yaw_rotation
from modular_vtol_model.errors import ConfigError, ModelError
from modular_vtol_model.module import DEFAULT_COP_OFFSET, DEFAULT_DIAMETER, STANDARD_GRAVITY, ModuleParams
from modular_vtol_model.vehicle import Payload, Vehicle
from modular_vtol_model.yaml_fields import mapping, no_unknown, number, read_yaml_file, type_name, vector3

_TOP_KEYS = {'name', 'gravity', 'module', 'modules', 'payload'}
_MODULE_REQUIRED = ('mass', 'thrust_range', 'vane_limit', 'k_lift', 'k_lift_yaw')
_MODULE_OPTIONAL = ('cop_offset', 'inertia', 'diameter', 'max_thrust')
_DEFINITION1_KEYS = {'psi', 'r', 'h'}
_POSITION_KEYS = {'position', 'yaw'}
_PAYLOAD_KEYS = {'mass', 'position'}


def load_vehicle(path: str | Path) -> Vehicle:
    """Read and validate a vehicle YAML file.

    Raises:
        ConfigError: the file is missing or unreadable, is not YAML, or a field is
            unknown, of the wrong type, non-finite or out of range; or the modules
            violate constraint (5).
    """
    return vehicle_from_mapping(read_yaml_file(path), source=str(path))


def vehicle_from_mapping(data: Any, source: str = '<mapping>') -> Vehicle:
    """Validate an already parsed vehicle description (same schema as the file)."""
    top = mapping(data, source, '<root>')
    no_unknown(top, _TOP_KEYS, source, '')
    for key in ('module', 'modules'):
        if key not in top:
            raise ConfigError(source, key, 'missing (required)')
    name = top.get('name', Path(source).stem)
    if not isinstance(name, str):
        raise ConfigError(source, 'name', f'must be a string, got {type(name).__name__}')
    gravity = number(top.get('gravity', STANDARD_GRAVITY), source, 'gravity', positive=True)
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
            for p, y in zip(vehicle.positions, vehicle.yaws)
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
    values = {key: number(data[key], source, f'module.{key}', positive=True) for key in _MODULE_REQUIRED}
    cop_offset = number(data.get('cop_offset', DEFAULT_COP_OFFSET), source, 'module.cop_offset')
    diameter = number(data.get('diameter', DEFAULT_DIAMETER), source, 'module.diameter', positive=True)
    kwargs: dict[str, Any] = {}
    if 'inertia' in data:
        kwargs['inertia'] = _inertia(data['inertia'], source)
    if data.get('max_thrust') is not None:
        kwargs['max_thrust'] = number(data['max_thrust'], source, 'module.max_thrust', positive=True)
    return ModuleParams(cop_offset=cop_offset, diameter=diameter, **values, **kwargs)


def _inertia(value: Any, source: str) -> np.ndarray:
    field = 'module.inertia'
    if isinstance(value, (list, tuple)) and len(value) == 3 and all(isinstance(v, (list, tuple)) for v in value):
        rows = [vector3(row, source, f'{field}[{k}]') for k, row in enumerate(value)]
        matrix = np.array(rows)
    elif isinstance(value, (list, tuple)) and len(value) == 3:
        matrix = np.diag(vector3(value, source, field))
    else:
        raise ConfigError(source, field, 'must be 3 principal moments or a 3x3 matrix')
    if not np.allclose(matrix, matrix.T, atol=1e-12):
        raise ConfigError(source, field, 'must be symmetric')
    if np.linalg.eigvalsh(matrix).min() <= 0:
        raise ConfigError(source, field, 'must be positive definite')
    return matrix


def _modules(value: Any, source: str) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(value, list) or not value:
        raise ConfigError(source, 'modules', f'must be a non-empty list, got {type_name(value)}')
    positions, yaws = [], []
    for k, entry in enumerate(value):
        field = f'modules[{k}]'
        item = mapping(entry, source, field)
        keys = set(item)
        if keys <= _DEFINITION1_KEYS and keys:
            psi = number(item.get('psi', 0.0), source, f'{field}.psi')
            r = number(item.get('r', 0.0), source, f'{field}.r', non_negative=True)
            h = number(item.get('h', 0.0), source, f'{field}.h')
            positions.append(-yaw_rotation(psi) @ np.array([r, 0.0, h]))
            yaws.append(psi)
        elif keys <= _POSITION_KEYS and 'position' in keys:
            positions.append(vector3(item['position'], source, f'{field}.position'))
            yaws.append(number(item.get('yaw', 0.0), source, f'{field}.yaw'))
        else:
            unknown = sorted(keys - _DEFINITION1_KEYS - _POSITION_KEYS)
            if unknown:
                raise ConfigError(source, f'{field}.{unknown[0]}', 'unknown key (known: h, position, psi, r, yaw)')
            raise ConfigError(source, field, 'give either psi/r/h (Definition 1) or position/yaw, not both')
    return np.array(positions), np.array(yaws)


def payload_from_mapping(value: Any, source: str) -> Payload:
    """A ``payload`` section (vehicle and scenario files): mass (kg, > 0), position (m,
    structure frame FRD, default the origin)."""
    data = mapping(value, source, 'payload')
    no_unknown(data, _PAYLOAD_KEYS, source, 'payload.')
    if 'mass' not in data:
        raise ConfigError(source, 'payload.mass', 'missing (required)')
    mass = number(data['mass'], source, 'payload.mass', positive=True)
    position = vector3(data.get('position', [0.0, 0.0, 0.0]), source, 'payload.position')
    return Payload(mass=mass, position=position)


"""Vehicle model of modular ducted-fan aerial robots (pure numpy/scipy, no ROS).

Frames are the paper's: body FRD (z down, along the propeller spin axis, thrust
along -z), world NED (gravity is ``+g e3``). ROS conversions live in
:mod:`modular_vtol_model.model.frames`.

Typical use::

    from modular_vtol_model import load_vehicle
    vehicle = load_vehicle('config/vehicles/planar3.yaml')
    vehicle.ranks()          # (6, 4): rank B_FA, rank B_VT, conditions (12)-(13)
"""

from modular_vtol_model.errors import ConfigError, ModelError
from modular_vtol_model.model.config import load_vehicle, vehicle_from_mapping
from modular_vtol_model.model.module import ModuleParams
from modular_vtol_model.model.vehicle import Payload, Vehicle

__all__ = [
    'ConfigError',
    'ModelError',
    'ModuleParams',
    'Payload',
    'Vehicle',
    'load_vehicle',
    'vehicle_from_mapping',
]

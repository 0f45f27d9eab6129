"""``modular-vtol generate ring|stack``: write a standard formation as a vehicle file.

Modules closer than their diameter are refused (one line, exit 2) unless ``--force``.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import Any

from modular_vtol_model.model import generate
from modular_vtol_model.model.config import load_vehicle, save_vehicle


def register(subparsers: Any) -> None:
    """Add the ``generate`` subcommand."""
    parser = subparsers.add_parser('generate', help='write a ring or stack vehicle file')
    parser.add_argument(
        'shape', choices=['ring', 'stack'], help='ring: planar circle (eq. 18); stack: one axis (eq. 16)'
    )
    parser.add_argument('--modules', type=int, required=True, metavar='N', help='number of modules')
    parser.add_argument('--radius', type=float, default=0.7, metavar='M', help='ring radius r (m), default 0.7')
    parser.add_argument('--spacing', type=float, default=1.4, metavar='M', help='stack spacing (m), default 1.4')
    parser.add_argument(
        '--module-from',
        metavar='CONFIG',
        help='copy the module parameters from this vehicle file (default: the prototype of Section V-A)',
    )
    parser.add_argument('--name', help='vehicle name (default ringN / stackN)')
    parser.add_argument(
        '--force',
        action='store_true',
        help='write the file even if modules overlap (centres closer than the module diameter)',
    )
    parser.add_argument('-o', '--output', required=True, metavar='FILE', help='vehicle YAML to write')
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Build the formation, write it, and say where."""
    module = load_vehicle(args.module_from).module if args.module_from else generate.PROTOTYPE_MODULE
    if args.shape == 'ring':
        vehicle = generate.ring(module, args.modules, args.radius)
    else:
        vehicle = generate.stack(module, args.modules, args.spacing)
    if args.name:
        vehicle = replace(vehicle, name=args.name)
    if not args.force:
        generate.check_spacing(vehicle)
    save_vehicle(vehicle, args.output)
    print(f'wrote {args.output}: {vehicle.name}, {vehicle.n_modules} module(s)')
    return 0

"""``modular-vtol``: the command line. Each subcommand is a module of
:mod:`modular_vtol_sim.cli.commands`, discovered at start-up.

Exit status: 0 success, 1 the command ran but its answer is negative where it says
so (e.g. cannot hover), 2 user error (bad file, field or argument), one line on
stderr and never a traceback. A bad file's every failure (syntax, nesting, size,
aliases, duplicate keys, out-of-range numbers) is a :class:`ConfigError` from the loader;
other exceptions are bugs and keep their traceback.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import re
import sys
from collections.abc import Sequence

from modular_vtol_model.errors import CommandError, ModelError, one_line
from modular_vtol_sim.cli import commands

#: Exit status of a user error, as argparse uses.
USER_ERROR = 2

#: What every parser takes for a negative number rather than an option. argparse's own
#: test (Python 3.11-3.12: ``-5``, ``-.5``) misses exponents and non-finite values, so
#: ``--wrench -1e308 ...`` or ``-inf`` ended in a usage error instead of an answer or
#: the one-line "must be finite" refusal.
NEGATIVE_NUMBER = re.compile(r'^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$', re.IGNORECASE)


def accept_negative_numbers(parser: argparse.ArgumentParser) -> None:
    """Give ``parser`` and all its subcommand parsers :data:`NEGATIVE_NUMBER` (argparse has
    no public hook for it)."""
    parser._negative_number_matcher = NEGATIVE_NUMBER
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                accept_negative_numbers(child)


def build_parser() -> argparse.ArgumentParser:
    """The parser with every subcommand found in :mod:`modular_vtol_sim.cli.commands`."""
    parser = argparse.ArgumentParser(
        prog='modular-vtol',
        description='Design, analyse, allocate for and simulate modular ducted-fan aerial robots.',
    )
    subparsers = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f'{commands.__name__}.{info.name}')
        module.register(subparsers)
    accept_negative_numbers(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``modular-vtol``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except (ModelError, CommandError, OSError) as exc:
        print(one_line(f'modular-vtol {args.command}: error: {exc}'), file=sys.stderr)
        return USER_ERROR
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())

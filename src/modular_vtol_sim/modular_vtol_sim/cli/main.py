"""``modular-vtol``: the command line. Each subcommand is a module of
:mod:`modular_vtol_sim.cli.commands`, discovered at start-up.

Exit status: 0 success, 1 the command ran but its answer is negative where it says
so (e.g. cannot hover), 2 user error (bad file, field or argument), one line on
stderr and never a traceback. A bad file's every failure (syntax, nesting, size,
aliases, duplicate keys, out-of-range numbers) is a :class:`ConfigError` from the loader;
other exceptions are bugs and keep their traceback. A bad option prints the usage of
the (sub)command it was given to, e.g. ``usage: modular-vtol allocate ...``, and exits 2.

Output closed early (``modular-vtol analyze CONFIG | head -2``) ends the command
quietly with status 141, 128 + SIGPIPE, as a shell reports a program that a closed
pipe stopped (``set -o pipefail`` sees it as with any other tool).
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import re
import sys
from collections.abc import Sequence

from modular_vtol_model.errors import CommandError, ModelError, one_line
from modular_vtol_sim.cli import commands

#: Exit status of a user error, as argparse uses.
USER_ERROR = 2
#: Exit status when stdout is closed early: 128 + SIGPIPE (13), as shells report it.
CLOSED_PIPE = 141
#: The distribution whose version ``--version`` prints.
DISTRIBUTION = 'modular-vtol-sim'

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


def package_version() -> str:
    """The installed version of :data:`DISTRIBUTION`."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(DISTRIBUTION)
    except PackageNotFoundError:
        return 'unknown (not installed)'


def build_parser() -> argparse.ArgumentParser:
    """The parser with every subcommand found in :mod:`modular_vtol_sim.cli.commands`."""
    parser = argparse.ArgumentParser(
        prog='modular-vtol',
        description='Design, analyse, allocate for and simulate modular ducted-fan aerial robots.',
    )
    parser.add_argument('--version', action='version', version=f'%(prog)s {package_version()}')
    subparsers = parser.add_subparsers(dest='command', metavar='COMMAND', required=True)
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f'{commands.__name__}.{info.name}')
        module.register(subparsers)
    accept_negative_numbers(parser)
    return parser


def chosen_parser(parser: argparse.ArgumentParser, args: argparse.Namespace) -> argparse.ArgumentParser:
    """The innermost (sub)command parser ``args`` were parsed by (``bag info`` in
    ``modular-vtol bag info DIR``)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            child = action.choices.get(getattr(args, action.dest, None) or '')
            if child is not None:
                return chosen_parser(child, args)
    return parser


def parse_arguments(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace:
    """``parser.parse_args``, except that unknown arguments are reported with the usage of
    the subcommand they were given to rather than the top-level one."""
    args, unknown = parser.parse_known_args(argv)
    if unknown:
        chosen_parser(parser, args).error(f'unrecognized arguments: {" ".join(unknown)}')
    return args


def _quiet_closed_pipe() -> int:
    """Output went to a closed pipe: point stdout at /dev/null, so that the interpreter's
    last flush at exit does not fail again, and return :data:`CLOSED_PIPE`."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    finally:
        os.close(devnull)
    return CLOSED_PIPE


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``modular-vtol``; returns the exit status."""
    try:
        parser = build_parser()
        args = parse_arguments(parser, argv)
        try:
            status = int(args.handler(args) or 0)
        except BrokenPipeError:
            raise
        except (ModelError, CommandError, OSError) as exc:
            print(one_line(f'modular-vtol {args.command}: error: {exc}'), file=sys.stderr)
            return USER_ERROR
        except KeyboardInterrupt:
            return 130
        sys.stdout.flush()  # a closed pipe shows here, while it can still be handled
        return status
    except BrokenPipeError:
        return _quiet_closed_pipe()


if __name__ == '__main__':
    sys.exit(main())

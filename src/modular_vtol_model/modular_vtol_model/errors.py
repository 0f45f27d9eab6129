"""Domain exceptions of the vehicle model, with messages a user can act on."""

from __future__ import annotations

#: Longest error message printed (characters): a message quotes keys and values from
#: the user's file, which may be megabytes long; the start says what is wrong.
MAX_MESSAGE_LENGTH = 500


def one_line(text: str, limit: int = MAX_MESSAGE_LENGTH) -> str:
    """``text`` as one printable line: control and separator characters (newlines, tabs,
    U+2028, NUL, ...) escaped as ``\\n``, ``\\x00``, ``\\u2028``, and text beyond ``limit``
    characters cut with ``...``, so that an error quoting hostile input stays one line.

    >>> one_line('bad key "a\\nb"\\t\\x00')
    'bad key "a\\\\nb"\\\\t\\\\x00'
    """
    escaped = ''.join(c if c.isprintable() else repr(c)[1:-1] for c in text[: limit + 1])
    return escaped if len(escaped) <= limit else escaped[: limit - 3] + '...'


class ModelError(ValueError):
    """A vehicle, payload or argument that the model cannot represent."""


class ConfigError(ModelError):
    """A vehicle file that cannot be loaded, naming the file and the field.

    ``str(error)`` is one line: ``FILE: FIELD: PROBLEM`` (see :func:`one_line`).
    """

    def __init__(self, source: str, field: str, problem: str) -> None:
        self.source = source
        self.field = field
        self.problem = problem
        super().__init__(one_line(f'{source}: {field}: {problem}'))

    def __reduce__(self) -> tuple[type[ConfigError], tuple[str, str, str]]:
        """Pickled by its three parts, so that it crosses a process pool (a sweep's worker) whole."""
        return (type(self), (self.source, self.field, self.problem))


class CommandError(ModelError):
    """A user error in the arguments of a command or a node (a bad option combination,
    an output that exists already, an unreadable input): one line, exit status 2."""

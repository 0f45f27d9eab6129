"""Domain exceptions of the vehicle model, with messages a user can act on."""
from __future__ import annotations


class ModelError(ValueError):
    """A vehicle, payload or argument that the model cannot represent."""


class ConfigError(ModelError):
    """A vehicle file that cannot be loaded, naming the file and the field.

    ``str(error)`` is one line: ``FILE: FIELD: PROBLEM``.
    """

    def __init__(self, source: str, field: str, problem: str) -> None:
        self.source = source
        self.field = field
        self.problem = problem
        super().__init__(f'{source}: {field}: {problem}')

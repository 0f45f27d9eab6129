"""File names in parameter files and on the command line: plain paths,
``package://<package>/<path>`` and the bare names of shipped files.

A plain path is taken as it is, relative to the current working folder. A package URL,
``package://modular_vtol_model/config/vehicles/planar3.yaml``, names the file
``config/vehicles/planar3.yaml`` of that package's share directory, so a parameter file
that uses it works from any working folder. ``ament_index_python`` is not needed: the
share directory is the first of these that holds the package's ``package.xml``:

1. where Python imports the package from (found without importing it):
   an installed package, ``<prefix>/lib/pythonX.Y/site-packages/<package>`` (colcon,
   pip), has its share directory at ``<prefix>/share/<package>``; a package imported
   from a source checkout, ``src/<package>/<package>`` (the development venv's editable
   install), uses its source folder ``src/<package>``, which mirrors the installed share
   directory (its ``config/`` links to the checkout's ``config/``).
2. ``<prefix>/share/<package>`` for each prefix of ``AMENT_PREFIX_PATH`` in order (set
   by a sourced ``install/setup.bash``).
3. the install prefix of this package, ``modular_vtol_model``, and beside it colcon's
   isolated layout ``<prefix>/../<package>``: ``share/<package>`` under each.
4. ``sys.prefix/share/<package>`` (a pip install into the running environment).

A command argument may also name a file the packages ship by its bare name
(:func:`shipped_file`): a scenario ``reconfigure``, not an existing path, is
``config/scenarios/reconfigure.yaml`` of ``modular_vtol_sim``'s share directory.

>>> resolve_path('config/vehicles/planar3.yaml')
PosixPath('config/vehicles/planar3.yaml')
>>> resolve_path('package://modular_vtol_model/config/vehicles/planar3.yaml').name
'planar3.yaml'
"""

from __future__ import annotations

import importlib.util
import os
import re
import sys
from collections.abc import Iterator
from pathlib import Path, PurePosixPath

from modular_vtol_model.errors import ConfigError

#: The URL scheme of a file inside a package's share directory.
PACKAGE_SCHEME = 'package://'

#: A ROS package name (REP 144): lower-case letters, digits and underscores.
_PACKAGE_NAME = re.compile(r'[a-z][a-z0-9_]*')

#: Levels above an installed package's folder searched for ``share/<package>``:
#: ``site-packages``, ``pythonX.Y``, ``lib`` and the prefix (Debian's ``dist-packages``
#: sits one level higher).
_PREFIX_SEARCH_DEPTH = 4


def is_package_url(name: str | Path) -> bool:
    """Whether ``name`` is a ``package://`` URL."""
    return isinstance(name, str) and name.startswith(PACKAGE_SCHEME)


def resolve_path(name: str | Path) -> Path:
    """The file that ``name`` (a plain path or a ``package://`` URL) names.

    A plain path is returned as it is (relative to the current folder); whether it
    exists is for the reader to say.

    Raises:
        ConfigError: field ``<file>``, naming the URL: malformed, the package not
            found (with where it was looked for) or the file not in its share directory.
    """
    if not is_package_url(name):
        return Path(name)
    url = str(name)
    package, _, relative = url[len(PACKAGE_SCHEME) :].partition('/')
    if not _PACKAGE_NAME.fullmatch(package):
        raise ConfigError(url, '<file>', f'not a package name: {package!r} (package://<package>/<path>)')
    parts = PurePosixPath(relative).parts
    if not relative or relative.startswith('/') or '..' in parts:
        raise ConfigError(url, '<file>', 'needs a relative path inside the package, without ..')
    share = package_share_directory(package)
    if share is None:
        raise ConfigError(
            url,
            '<file>',
            f'package {package} not found (looked where Python imports it from, under AMENT_PREFIX_PATH, '
            f'beside the install prefix of modular_vtol_model and in {sys.prefix}/share)',
        )
    path = share.joinpath(*parts)
    if not path.is_file():
        raise ConfigError(url, '<file>', f'no such file in the share directory {share} of {package}')
    return path


def shipped_file(name: str | Path, package: str, folder: str, kind: str) -> Path:
    """The file a command argument ``name`` names, where ``package`` ships files of one
    ``kind`` (scenarios, ...) as ``<share directory>/<folder>/<name>.yaml``.

    A bare name (no folder, no suffix) that is not an existing path is the shipped file
    of that name; anything else is what :func:`resolve_path` makes of it (a plain path,
    whose reader says whether it exists, or a package URL).

    >>> shipped_file('ring8', 'modular_vtol_model', 'config/vehicles', 'vehicle').name
    'ring8.yaml'

    Raises:
        ConfigError: field ``<file>``, naming ``name``: a bare name no shipped file has
            (listing the shipped names), or what :func:`resolve_path` raises.
    """
    text = str(name)
    bare = bool(text) and PurePosixPath(text).name == text and not PurePosixPath(text).suffix
    if not bare or Path(text).is_file():
        return resolve_path(name)
    shipped = shipped_files(package, folder)
    if text in shipped:
        return shipped[text]
    names = ', '.join(shipped) or f'none found: no share directory of {package} with {folder}'
    raise ConfigError(text, '<file>', f'no such file, nor a shipped {kind} (shipped: {names})')


def shipped_files(package: str, folder: str) -> dict[str, Path]:
    """The ``.yaml`` files in ``<folder>`` of ``package``'s share directory by name (the
    file's stem), sorted; {} when there is none."""
    share = package_share_directory(package)
    if share is None:
        return {}
    files = share.joinpath(*PurePosixPath(folder).parts).glob('*.yaml')
    return {p.stem: p for p in sorted(files) if p.is_file()}


def package_share_directory(package: str) -> Path | None:
    """The share directory of ``package`` (see the module docstring), None if not found."""
    for candidate in _share_candidates(package):
        if (candidate / 'package.xml').is_file():
            return candidate
    return None


def _share_candidates(package: str) -> Iterator[Path]:
    imported = _import_folder(package)
    if imported is not None:
        source = imported.parent
        if (source / 'setup.py').is_file():
            yield source
        for ancestor in list(imported.parents)[:_PREFIX_SEARCH_DEPTH]:
            yield ancestor / 'share' / package
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            yield Path(prefix) / 'share' / package
    own = _own_prefix()
    if own is not None:
        yield own / 'share' / package
        yield own.parent / package / 'share' / package
    yield Path(sys.prefix) / 'share' / package


def _import_folder(package: str) -> Path | None:
    """The folder Python would import top-level ``package`` from (nothing is imported)."""
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations)))


def _own_prefix() -> Path | None:
    """The install prefix this package lies under (the folder holding
    ``share/modular_vtol_model``), None when it runs from a source checkout."""
    folder = Path(__file__).absolute().parents[1]
    for ancestor in list(folder.parents)[:_PREFIX_SEARCH_DEPTH]:
        if (ancestor / 'share' / folder.name / 'package.xml').is_file():
            return ancestor
    return None

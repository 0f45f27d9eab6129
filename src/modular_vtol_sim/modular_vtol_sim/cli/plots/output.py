"""Where and how the command line writes figures: one check of an output path before any
work starts, and one way of saving (format from the extension, resolution, no clipping).

Every figure option (``bag plot -o``, ``simulate --plot``, ``sweep --plot``, ``compare
--figure``, ``analyze --plot-format``) goes through :func:`check_figure_path` first, so a
path the command could not write is refused in one line (exit status 2) before a bag is
read or a flight simulated, and through :func:`save_figure` at the end. Importing this
module does not import matplotlib.

>>> check_figure_path('out/run.PDF', '--plot', must_exist=False)
'pdf'
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from modular_vtol_model.errors import CommandError

#: Formats the figure options accept, by file extension (lower case, no dot).
FIGURE_FORMATS: tuple[str, ...] = ('png', 'svg', 'pdf')

#: Resolution of raster figures (dots per inch): print quality for a paper's column.
FIGURE_DPI = 150


def figure_format(path: str | Path) -> str | None:
    """The format of ``path`` by its extension, or None when it is not one of :data:`FIGURE_FORMATS`.

    >>> figure_format('a/b.svg'), figure_format('plot.txt'), figure_format('plot')
    ('svg', None, None)
    """
    suffix = Path(path).suffix.lower().lstrip('.')
    return suffix if suffix in FIGURE_FORMATS else None


def check_figure_path(path: str | Path, option: str, *, must_exist: bool = True) -> str:
    """The format of the figure file ``path`` given with ``option``; raises
    :class:`CommandError` (one line naming the path and the supported formats) when the
    extension is not a supported one or, with ``must_exist``, when its folder does not
    exist or ``path`` is a folder."""
    fmt = figure_format(path)
    supported = ', '.join(f'.{f}' for f in FIGURE_FORMATS)
    if fmt is None:
        raise CommandError(f'{option} {path}: unsupported figure format; the supported formats are {supported}')
    if must_exist:
        target = Path(path)
        folder = target.parent if str(target.parent) else Path('.')
        if not folder.is_dir():
            raise CommandError(f'{option} {path}: folder {folder} does not exist (figure formats: {supported})')
        if target.is_dir():
            raise CommandError(f'{option} {path}: is a folder, not a figure file (figure formats: {supported})')
    return fmt


def check_figure_format(fmt: str, option: str) -> str:
    """``fmt`` (an extension with or without the dot, any case) as one of
    :data:`FIGURE_FORMATS`; raises :class:`CommandError` otherwise.

    >>> check_figure_format('.SVG', '--plot-format')
    'svg'
    """
    name = fmt.lower().lstrip('.')
    if name not in FIGURE_FORMATS:
        supported = ', '.join(FIGURE_FORMATS)
        raise CommandError(f'{option} {fmt}: unsupported figure format; the supported formats are {supported}')
    return name


def save_figure(fig: Any, path: str | Path, dpi: int = FIGURE_DPI) -> Path:
    """Write the matplotlib Figure ``fig`` to ``path`` in the format of its extension
    (checked with :func:`check_figure_path`), at ``dpi`` for PNG, trimmed to what is drawn
    (``bbox_inches='tight'``: no label or legend outside the canvas is cut); closes it."""
    import matplotlib.pyplot as plt

    out = Path(path)
    fmt = check_figure_path(out, 'figure', must_exist=False)
    try:
        fig.savefig(out, format=fmt, dpi=dpi, bbox_inches='tight', pad_inches=0.05)
    finally:
        plt.close(fig)
    return out

"""Phi_f and Phi_tau (eq. 14) as shaded 3-D polytopes with the hover wrench marked.

The paper's Figures 3-6 for the preset vehicles, and one comparison figure across
vehicles. Exact facets come from :mod:`modular_vtol_model.analysis.zonotope`; this module only
draws them. Body FRD axes; the z axis is drawn pointing down, as in the frame. Figures
are written by :func:`~modular_vtol_sim.cli.plots.output.save_figure`: PNG at 150 dpi,
SVG or PDF by the extension, trimmed so that no label is cut.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
matplotlib.rcParams['axes.unicode_minus'] = False  # ASCII '-' stays legible at 6 pt

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection  # noqa: E402
from numpy.typing import ArrayLike, NDArray  # noqa: E402

from modular_vtol_model.analysis.hover import force_set, hover_feasibility, torque_set  # noqa: E402
from modular_vtol_model.analysis.zonotope import Zonotope  # noqa: E402
from modular_vtol_model.model.vehicle import Vehicle  # noqa: E402
from modular_vtol_sim.cli.plots.output import save_figure  # noqa: E402

#: Direction of the light for the facet shading (axes coordinates, unit).
LIGHT = np.array([-0.4, -0.5, -0.77]) / np.linalg.norm([-0.4, -0.5, -0.77])
FORCE_COLOUR = np.array([0.25, 0.45, 0.80])
TORQUE_COLOUR = np.array([0.85, 0.50, 0.20])
#: No axis of a box aspect is drawn shorter than this fraction of the longest one.
MIN_ASPECT = 0.25


def draw_zonotope(ax, z: Zonotope, colour: NDArray[np.float64], point: ArrayLike, units: str, symbol: str) -> None:
    """Draw a 3-D zonotope ``z`` on ``ax`` with ``point`` (the hover wrench part) marked."""
    faces = z.faces3d()
    p = np.asarray(point, dtype=float)
    if faces.dimension == 3:
        polygons = [faces.vertices[f] for f in faces.facets]
        shade = 0.45 + 0.55 * np.clip(-(faces.normals @ LIGHT), 0.0, 1.0)
        colours = np.clip(shade[:, None] * colour[None, :], 0.0, 1.0)
        ax.add_collection3d(
            Poly3DCollection(polygons, facecolors=colours, edgecolors=(0.1, 0.1, 0.1, 0.6), linewidths=0.3, alpha=0.55)
        )
    elif faces.dimension == 2:
        ax.add_collection3d(Poly3DCollection([faces.vertices], facecolors=[colour], alpha=0.55))
    elif faces.dimension == 1:
        ax.add_collection3d(Line3DCollection([faces.vertices], colors=[colour], linewidths=2))
    inside = z.contains(p)
    ax.scatter(
        *p,
        color='crimson' if inside else 'black',
        marker='o' if inside else 'x',
        s=40,
        depthshade=False,
        label='hover' if inside else 'hover (not attainable)',
    )
    lo = np.minimum(faces.vertices.min(axis=0), p)
    hi = np.maximum(faces.vertices.max(axis=0), p)
    span = np.maximum(hi - lo, 1e-9)
    pad = 0.05 * span.max()
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_zlim(hi[2] + pad, lo[2] - pad)  # FRD: z down
    ax.set_box_aspect(np.maximum(span, MIN_ASPECT * span.max()))
    ax.set_xlabel(f'{symbol}x ({units})', fontsize=7, labelpad=-2)
    ax.set_ylabel(f'{symbol}y ({units})', fontsize=7, labelpad=-2)
    ax.set_zlabel(f'{symbol}z ({units}, down)', fontsize=7, labelpad=-2)
    ax.tick_params(labelsize=6, pad=0)
    ax.locator_params(nbins=4)


def _title(z: Zonotope, name: str, margin: float) -> str:
    faces = z.faces3d()
    return f'{name}\nvolume {faces.volume:.3g}, {faces.n_vertices} V, {faces.n_facets} F, margin {margin:+.3g}'


def plot_vehicle_sets(
    vehicle: Vehicle,
    out_dir: str | Path,
    disturbance_force: ArrayLike = (0.0, 0.0, 0.0),
    disturbance_torque: ArrayLike = (0.0, 0.0, 0.0),
    fmt: str = 'png',
) -> Path:
    """Write ``<out_dir>/<name>_attainable.<fmt>`` (png, svg or pdf): (a) Phi_f, (b) Phi_tau
    with the hover wrench of eq. (21) marked; returns the path."""
    fig = vehicle_sets_figure(vehicle, disturbance_force, disturbance_torque)
    return save_figure(fig, Path(out_dir) / f'{vehicle.name}_attainable.{fmt}')


def vehicle_sets_figure(
    vehicle: Vehicle,
    disturbance_force: ArrayLike = (0.0, 0.0, 0.0),
    disturbance_torque: ArrayLike = (0.0, 0.0, 0.0),
) -> Figure:
    """The Figure that :func:`plot_vehicle_sets` writes; the caller closes it."""
    report = hover_feasibility(vehicle, disturbance_force, disturbance_torque)
    wrench = report.hover_wrench
    fig = plt.figure(figsize=(8.0, 4.0))
    ax_f = fig.add_subplot(1, 2, 1, projection='3d')
    ax_t = fig.add_subplot(1, 2, 2, projection='3d')
    forces, torques = force_set(vehicle), torque_set(vehicle)
    draw_zonotope(ax_f, forces, FORCE_COLOUR, wrench[:3], 'N', 'f')
    draw_zonotope(ax_t, torques, TORQUE_COLOUR, wrench[3:], 'N m', r'$\tau$')
    ax_f.set_title(_title(forces, r'(a) $\Phi_f$', report.force_margin), fontsize=8)
    ax_t.set_title(_title(torques, r'(b) $\Phi_\tau$', report.torque_margin), fontsize=8)
    verdict = 'can hover' if report.feasible else 'cannot hover'
    fig.suptitle(
        f'{vehicle.name}: N = {vehicle.n_modules}, rank B_FA / B_VT = {vehicle.ranks()[0]} / '
        f'{vehicle.ranks()[1]}, {verdict}',
        fontsize=9,
    )
    fig.subplots_adjust(left=0.0, right=0.97, bottom=0.08, top=0.85, wspace=0.12)
    return fig


def plot_comparison(vehicles: Sequence[Vehicle], path: str | Path) -> Path:
    """One figure: Phi_f (top row) and Phi_tau (bottom row) of every vehicle, same scale
    per row, hover point marked, in the format of the extension of ``path`` (png, svg or
    pdf); returns the path."""
    return save_figure(comparison_figure(vehicles), path)


def comparison_figure(vehicles: Sequence[Vehicle]) -> Figure:
    """The Figure that :func:`plot_comparison` writes; the caller closes it."""
    n = len(vehicles)
    fig = plt.figure(figsize=(2.6 * n + 0.4, 6.0))
    sets = [(force_set(v), torque_set(v)) for v in vehicles]
    hovers = [v.hover_wrench() for v in vehicles]
    for row, (colour, units, symbol) in enumerate(((FORCE_COLOUR, 'N', 'f'), (TORQUE_COLOUR, 'N m', r'$\tau$'))):
        # common half-ranges about each set's own centre, so sizes compare by eye
        spans = np.array(
            [(s[row].faces3d().vertices.max(axis=0) - s[row].faces3d().vertices.min(axis=0)) for s in sets]
        )
        half = spans.max(axis=0) / 2 * 1.05
        for col, (vehicle, s, hover) in enumerate(zip(vehicles, sets, hovers, strict=True)):
            ax = fig.add_subplot(2, n, row * n + col + 1, projection='3d')
            z = s[row]
            point = hover[:3] if row == 0 else hover[3:]
            draw_zonotope(ax, z, colour, point, units, symbol)
            centre = z.center
            ax.set_xlim(centre[0] - half[0], centre[0] + half[0])
            ax.set_ylim(centre[1] - half[1], centre[1] + half[1])
            ax.set_zlim(centre[2] + half[2], centre[2] - half[2])
            ax.set_box_aspect(np.maximum(half, MIN_ASPECT * half.max()))
            label = r'$\Phi_f$' if row == 0 else r'$\Phi_\tau$'
            ax.set_title(f'{vehicle.name} {label}\nvolume {z.volume():.3g}', fontsize=8)
    fig.subplots_adjust(left=0.0, right=0.96, bottom=0.03, top=0.93, wspace=0.12, hspace=0.25)
    return fig

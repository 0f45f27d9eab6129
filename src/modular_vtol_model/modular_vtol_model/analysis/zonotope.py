"""Zonotopes: linear images of a box, the attainable sets of eq. (14), for any matrix.

``Z = {A x : lower <= x <= upper}`` with ``A`` of shape (k, m) is the zonotope
``c + G [-1, 1]^m`` with centre ``c = A (lower + upper) / 2`` and generators (columns)
``G = A diag((upper - lower) / 2)``. Nothing here knows about aerial vehicles: the same
tools serve a quadrotor, a tilt-rotor or the modular vehicles of the paper.

Exact geometry without hulling the 2^m box corners:

* facets come from generator subsets: in an r-dimensional zonotope every facet is
  parallel to r - 1 generators, so its normal is their generalised cross product and its
  offset is the support function ``h(n) = n.c + sum_k |n.g_k|``. In 3-D these are the
  O(m^2) generator pairs.
* vertices (3-D) are ``c + G s`` for the sign vectors ``s`` of the facets' corners.
* the volume (3-D) is ``(1/3) sum_F area_F (h_F - n_F.c)`` (divergence theorem).

Parallel generators are merged and zero generators dropped first. A rank-deficient ``A``
gives a set of lower dimension: :attr:`Zonotope.dimension` reports the dimension of its
affine hull and every relative quantity (facets, membership, relative distance) is
computed inside that hull.

Call sequence::

    >>> import numpy as np
    >>> z = Zonotope.from_box(np.eye(3), -np.ones(3), np.ones(3))     # the cube [-1, 1]^3
    >>> z.dimension, round(z.volume(), 12), z.faces3d().n_vertices, z.faces3d().n_facets
    (3, 8.0, 8, 6)
    >>> round(z.signed_distance([0.5, 0.0, 0.0]), 12), round(z.signed_distance([2.0, 0.0, 0.0]), 12)
    (0.5, -1.0)
    >>> round(z.support([1.0, 1.0, 0.0]), 12)
    2.0

The available control authority index (ACAI) of Du, Quan, Yang and Cai (2015) for a
'+' quadrotor (rotor thrusts in [0, 6] N, arm 0.28 m, yaw coefficient 0.1 m) at hover:

    >>> d, k = 0.28, 0.1
    >>> A = np.array([[1, 1, 1, 1], [0, -d, 0, d], [d, 0, -d, 0], [-k, k, -k, k]])
    >>> round(control_authority_margin(A, np.zeros(4), np.full(4, 6.0), [15.0, 0, 0, 0]), 4)
    0.7299
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linprog, lsq_linear
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from modular_vtol_model.errors import ModelError
from modular_vtol_model.model.validation import finite_vector

#: Generators shorter than this fraction of the longest are dropped as zero: a column
#: scaled by a zero-width box side, or a structural zero of A at round-off (1e-16).
ZERO_GENERATOR_TOLERANCE = 1e-12

#: Two generators are parallel (and merged) when the sine of their angle is below this.
#: Structurally parallel columns (e.g. every module's thrust column of B_f) agree to
#: round-off, ~1e-16, and the chord test resolves angles to that; merging genuinely
#: distinct directions this close changes a volume by far less than 1e-9 of it.
PARALLEL_TOLERANCE = 1e-12

#: A generator lies in a hyperplane when |n.g| <= this * |g| (n unit). Structurally
#: coplanar generators (symmetric formations) meet it at round-off; the normals it is
#: tested against are accurate to ~1e-16 / kappa <= 2e-11 (see :data:`SLIVER_KAPPA`).
COPLANAR_TOLERANCE = 1e-10

#: Conditioning kappa of a normal built from generators: the size of their (generalised)
#: cross product over the product of their lengths (the sine of the angle of a pair).
#: Below this the normal is resolved only to ~1e-11: such a "sliver" pair (two nearly
#: parallel generators lie in many planes) is no evidence that a plane it shares a
#: generator with is its own. It joins a plane that holds both its generators, else it
#: makes a plane with the generators within :data:`SLIVER_ROUNDOFF` / kappa of it.
SLIVER_KAPPA = 1e-5

#: Round-off allowance of a sliver's normal: ~100 machine epsilons, divided by kappa.
SLIVER_ROUNDOFF = 2e-14

#: Relative singular-value threshold for the dimension of the affine hull, and for
#: (r - 1)-subsets of generators that do not span a hyperplane (their generalised cross
#: product is below this times the product of their lengths, Hadamard's bound).
RANK_TOLERANCE = 1e-9

#: A point belongs to the set when it violates no facet by more than this times the
#: set's size (sum of generator lengths): round-off of the offsets is ~1e-15 of the
#: size, and this is far below the 1e-6 resolution anybody asks of a margin.
MEMBERSHIP_TOLERANCE = 1e-11

#: Largest number of (r - 1)-subsets enumerated for an exact H-representation. Beyond
#: it (e.g. 6-D sets of more than ~60 generators) membership is decided by an LP.
MAX_FACET_CANDIDATES = 2_000_000

#: Facets sampled for the inside distance when the H-representation is too large: the
#: value is then an upper bound (see :attr:`Zonotope.exact_margin`).
SAMPLED_FACET_CANDIDATES = 200_000

#: Subsets processed per vectorised batch: the (batch, m) dot products stay below
#: ~50 MB for m = 256 generators.
_BATCH = 20_000


@dataclass(frozen=True, eq=False)
class Hyperplanes:
    """H-representation of a zonotope inside its affine hull: ``normals @ x <= offsets``.

    Attributes:
        normals: (F, k) unit outward normals, ambient coordinates, lying in the hull's
            direction space.
        offsets: (F,) support values h(n) (units of the set).
    """

    normals: NDArray[np.float64]
    offsets: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Faces3D:
    """Exact boundary of a 3-D zonotope (or of its affine hull's relative boundary).

    Attributes:
        vertices: (V, 3) vertex coordinates (units of the set).
        normals: (F, 3) unit outward normals of the facets (edges in the plane when
            ``dimension`` is 2).
        offsets: (F,) facet offsets, ``normals[i] @ x <= offsets[i]`` on the set.
        facets: F index arrays into ``vertices``, each in cyclic order (2-D facets of a
            solid; for a planar set its two end points per edge).
        volume: 3-D volume (0 unless ``dimension`` is 3).
        dimension: dimension of the affine hull (0-3).
    """

    vertices: NDArray[np.float64]
    normals: NDArray[np.float64]
    offsets: NDArray[np.float64]
    facets: list[NDArray[np.int64]]
    volume: float
    dimension: int

    @property
    def n_vertices(self) -> int:
        """V."""
        return int(self.vertices.shape[0])

    @property
    def n_facets(self) -> int:
        """F."""
        return int(self.normals.shape[0])


class Zonotope:
    """``c + G [-1, 1]^m`` in R^k, generators merged and zero ones dropped.

    Attributes:
        center: (k,) centre c.
        generators: (k, m') merged non-zero generators (columns).
        basis: (k, r) orthonormal basis of the directions of the affine hull.
    """

    def __init__(self, center: ArrayLike, generators: ArrayLike) -> None:
        c = np.asarray(center, dtype=float).reshape(-1)
        g = np.asarray(generators, dtype=float)
        if g.ndim != 2 or g.shape[0] != c.shape[0]:
            raise ModelError(f'generators must have shape (k, m) with k = {c.shape[0]}, got {g.shape}')
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(g))):
            raise ModelError('zonotope centre and generators must be finite')
        self.center = c
        self.generators = _merge_parallel(_drop_zero(g))
        self.basis = _range_basis(self.generators)

    @classmethod
    def from_box(cls, matrix: ArrayLike, lower: ArrayLike, upper: ArrayLike) -> Zonotope:
        """``{A x : lower <= x <= upper}``, A (k, m), lower and upper (m,)."""
        a = np.asarray(matrix, dtype=float)
        lo = np.asarray(lower, dtype=float).reshape(-1)
        hi = np.asarray(upper, dtype=float).reshape(-1)
        if a.ndim != 2 or lo.shape != (a.shape[1],) or hi.shape != lo.shape:
            raise ModelError(f'box bounds must have shape ({a.shape[-1]},) to match A of shape {a.shape}')
        if np.any(hi < lo):
            raise ModelError('box lower bounds must not exceed the upper bounds')
        return cls(a @ ((lo + hi) / 2.0), a * ((hi - lo) / 2.0))

    # ----- basic properties ---------------------------------------------------------------
    @property
    def ambient_dim(self) -> int:
        """k."""
        return int(self.center.shape[0])

    @property
    def dimension(self) -> int:
        """Dimension r of the affine hull (rank of the generators)."""
        return int(self.basis.shape[1])

    @property
    def n_generators(self) -> int:
        """m', after merging parallel and dropping zero generators."""
        return int(self.generators.shape[1])

    @cached_property
    def size(self) -> float:
        """Sum of generator lengths: the scale of every tolerance (units of the set)."""
        return float(np.linalg.norm(self.generators, axis=0).sum())

    def support(self, direction: ArrayLike) -> float:
        """h(d) = max_{z in Z} d.z = d.c + sum_k |d.g_k| (any d, not only unit)."""
        d = finite_vector(direction, self.ambient_dim, 'direction')
        return float(d @ self.center + np.abs(d @ self.generators).sum())

    # ----- H-representation ---------------------------------------------------------------
    @cached_property
    def _reduced_generators(self) -> NDArray[np.float64]:
        """G_r (r, m'): the generators in the hull's coordinates ``x = c + basis @ y``."""
        return self.basis.T @ self.generators

    @property
    def exact_margin(self) -> bool:
        """Whether :meth:`signed_distance` is exact (the H-representation is affordable)."""
        return self.facet_candidates() <= MAX_FACET_CANDIDATES

    def facet_candidates(self) -> int:
        """Number of (r - 1)-subsets of generators an H-representation enumerates."""
        r = self.dimension
        return 0 if r == 0 else math.comb(self.n_generators, r - 1)

    @cached_property
    def _reduced_hyperplanes(self) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """(normals (F, r), offsets (F,)) in hull coordinates, None when too many subsets."""
        r = self.dimension
        if r == 0:
            return np.zeros((0, 0)), np.zeros(0)
        if self.facet_candidates() > MAX_FACET_CANDIDATES:
            return None
        g_r = self._reduced_generators
        units = _hyperplane_normals(g_r)
        abs_sum = _abs_dot_sums(units, g_r)
        normals = np.concatenate([units, -units])
        return normals, np.concatenate([abs_sum, abs_sum])

    def hyperplanes(self) -> Hyperplanes | None:
        """Facets as ``normals @ x <= offsets`` inside the affine hull (ambient coordinates).

        None when the number of generator subsets exceeds :data:`MAX_FACET_CANDIDATES`.
        """
        reduced = self._reduced_hyperplanes
        if reduced is None:
            return None
        normals_r, offsets_r = reduced
        normals = normals_r @ self.basis.T
        return Hyperplanes(normals=normals, offsets=offsets_r + normals @ self.center)

    # ----- membership and distance --------------------------------------------------------
    def _split(self, point: ArrayLike) -> tuple[NDArray[np.float64], float]:
        """(coordinates in the hull (r,), distance of the point from the hull)."""
        q = finite_vector(point, self.ambient_dim, 'point') - self.center
        y = self.basis.T @ q
        return y, float(np.linalg.norm(q - self.basis @ y))

    def contains(self, point: ArrayLike) -> bool:
        """Whether ``point`` is in the set (exact: facets, or an LP when they are too many)."""
        y, off_hull = self._split(point)
        tol = MEMBERSHIP_TOLERANCE * max(self.size, 1.0)
        if off_hull > tol:
            return False
        reduced = self._reduced_hyperplanes
        if reduced is not None:
            normals, offsets = reduced
            return bool(normals.size == 0 or np.max(normals @ y - offsets) <= tol)
        if np.linalg.norm(y) <= tol:  # the centre (the LP would see a zero column)
            return True
        return _lp_gauge(self._reduced_generators, y) >= 1.0 - MEMBERSHIP_TOLERANCE

    def distance(self, point: ArrayLike) -> float:
        """Euclidean distance from ``point`` to the set (0 inside), by bounded least squares."""
        q = finite_vector(point, self.ambient_dim, 'point') - self.center
        if self.n_generators == 0:
            return float(np.linalg.norm(q))
        result = lsq_linear(self.generators, q, bounds=(-1.0, 1.0), method='bvls')
        return float(np.linalg.norm(self.generators @ result.x - q))

    def signed_distance(self, point: ArrayLike, relative: bool = False) -> float:
        """Signed distance to the boundary: positive inside, negative outside.

        Inside: the distance to the nearest facet (the radius of the largest ball about
        ``point`` inside the set). Outside: minus the distance to the set. With
        ``relative=False`` a set of dimension below k has no interior, so a point on it
        gets 0; with ``relative=True`` the boundary is the relative one, inside the hull.
        When the facets are too many (:attr:`exact_margin` is False) the inside value is
        the minimum over the first :data:`SAMPLED_FACET_CANDIDATES` generator subsets'
        facets: an upper bound. Membership and the outside value stay exact.
        """
        y, off_hull = self._split(point)
        tol = MEMBERSHIP_TOLERANCE * max(self.size, 1.0)
        if off_hull > tol or not self.contains(point):
            return -self.distance(point)
        if self.dimension < self.ambient_dim and not relative:
            return 0.0
        normals, offsets = self._inside_planes()
        if normals.size == 0:
            return 0.0
        return float(max(np.min(offsets - normals @ y), 0.0))

    def _inside_planes(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        reduced = self._reduced_hyperplanes
        if reduced is not None:
            return reduced
        g_r = self._reduced_generators
        units = _hyperplane_normals(g_r, limit=SAMPLED_FACET_CANDIDATES)
        abs_sum = _abs_dot_sums(units, g_r)
        return np.concatenate([units, -units]), np.concatenate([abs_sum, abs_sum])

    # ----- 3-D geometry ---------------------------------------------------------------------
    def volume(self) -> float:
        """k-dimensional volume (0 when the set is flat): exact, 3-D via facets, else via
        ``2^k sum_S |det G_S|`` over k-subsets."""
        if self.dimension < self.ambient_dim:
            return 0.0
        if self.ambient_dim == 3:
            return self.faces3d().volume
        k = self.ambient_dim
        if math.comb(self.n_generators, k) > MAX_FACET_CANDIDATES:
            raise ModelError(f'volume of a {k}-D zonotope with {self.n_generators} generators is too costly')
        total = 0.0
        for batch in _subsets(self.n_generators, k):
            total += float(np.abs(np.linalg.det(np.moveaxis(self.generators[:, batch], 1, 0))).sum())
        return float(2.0**k * total)

    def faces3d(self) -> Faces3D:
        """Vertices, facets (cyclic vertex lists), normals, offsets and volume of a 3-D set."""
        if self.ambient_dim != 3:
            raise ModelError(f'faces3d needs a set in R^3, this one is in R^{self.ambient_dim}')
        return self._faces3d

    @cached_property
    def _faces3d(self) -> Faces3D:
        r = self.dimension
        if r == 3:
            return _solid_faces(self.center, self.generators)
        if r == 2:
            return _flat_faces(self.center, self.generators, self.basis)
        if r == 1:
            g = self.generators.sum(axis=1) if self.n_generators else np.zeros(3)
            ends = np.array([self.center - g, self.center + g])
            u = self.basis[:, 0]
            half = float(np.abs(u @ self.generators).sum())
            normals = np.array([-u, u])
            return Faces3D(ends, normals, normals @ self.center + half, [np.array([0]), np.array([1])], 0.0, 1)
        return Faces3D(self.center[None, :].copy(), np.zeros((0, 3)), np.zeros(0), [], 0.0, 0)


def zonotope(matrix: ArrayLike, lower: ArrayLike, upper: ArrayLike) -> Zonotope:
    """The attainable set ``{A x : lower <= x <= upper}`` (shorthand for :meth:`Zonotope.from_box`)."""
    return Zonotope.from_box(matrix, lower, upper)


def control_authority_margin(matrix: ArrayLike, lower: ArrayLike, upper: ArrayLike, point: ArrayLike) -> float:
    """Available control authority index (Du, Quan, Yang, Cai 2015) of ``point``.

    The signed minimum distance from ``point`` to the boundary of
    ``{A x : lower <= x <= upper}``: positive inside, zero on the boundary, negative
    outside (minus the distance to the set). A rank-deficient ``A`` (no interior) gives
    0 for attainable points, as in the ACAI's definition of an uncontrollable system.
    Units are those of ``A x`` (mixed units are not rescaled).
    """
    return Zonotope.from_box(matrix, lower, upper).signed_distance(point)


# ----- helpers -------------------------------------------------------------------------------
def _drop_zero(g: NDArray[np.float64]) -> NDArray[np.float64]:
    norms = np.linalg.norm(g, axis=0)
    if norms.size == 0 or norms.max() == 0.0:
        return np.zeros((g.shape[0], 0))
    return g[:, norms > ZERO_GENERATOR_TOLERANCE * norms.max()]


def _merge_parallel(g: NDArray[np.float64]) -> NDArray[np.float64]:
    """Sum parallel generators (sign-aligned): the zonotope is unchanged."""
    m = g.shape[1]
    if m < 2:
        return g
    units = (g / np.linalg.norm(g, axis=0)).T  # (m, k)
    cosines = units @ units.T
    # candidates by cosine, decided by the chord |u_i -/+ u_j|, which resolves small
    # angles to round-off (1 - cos does not)
    i, j = np.nonzero(np.triu(np.abs(cosines) > 0.5, 1))
    sign = np.sign(cosines[i, j])
    chord = units[i] - sign[:, None] * units[j]
    close = np.einsum('pk,pk->p', chord, chord) <= PARALLEL_TOLERANCE**2
    if not np.any(close):
        return g
    parallel = np.eye(m, dtype=bool)
    opposite = np.zeros((m, m), dtype=bool)
    parallel[i[close], j[close]] = parallel[j[close], i[close]] = True
    opposite[i[close], j[close]] = opposite[j[close], i[close]] = sign[close] < 0
    assigned = np.zeros(m, dtype=bool)
    merged = []
    for column in range(m):
        if assigned[column]:
            continue
        group = parallel[column] & ~assigned
        assigned |= group
        merged.append(g[:, group] @ np.where(opposite[column, group], -1.0, 1.0))
    return np.stack(merged, axis=1)


def _range_basis(g: NDArray[np.float64]) -> NDArray[np.float64]:
    k = g.shape[0]
    if g.shape[1] == 0:
        return np.zeros((k, 0))
    u, s, _ = np.linalg.svd(g, full_matrices=False)
    rank = int(np.sum(s > RANK_TOLERANCE * s[0])) if s[0] > 0 else 0
    return u[:, :rank]


def _subsets(m: int, size: int, limit: int | None = None) -> Iterator[NDArray[np.int64]]:
    """All size-subsets (size >= 1) of range(m) as (batch, size) index arrays, lexicographic."""
    combos: Iterator[tuple[int, ...]] = itertools.combinations(range(m), size)
    if limit is not None:
        combos = itertools.islice(combos, limit)
    while True:
        chunk = np.fromiter(itertools.chain.from_iterable(itertools.islice(combos, _BATCH)), dtype=np.int64)
        if chunk.size == 0:
            return
        yield chunk.reshape(-1, size)


def _coplanar_sine(kappa: NDArray[np.float64]) -> NDArray[np.float64]:
    """Sine below which a generator lies in the hyperplane of a normal of conditioning kappa."""
    return np.where(kappa < SLIVER_KAPPA, SLIVER_ROUNDOFF / kappa, COPLANAR_TOLERANCE)


def _cross_normals(g: NDArray[np.float64], subsets: NDArray[np.int64]) -> NDArray[np.float64]:
    """Generalised cross products of (r - 1)-subsets of the columns of g (r, m): (C, r)."""
    r = g.shape[0]
    mats = np.moveaxis(g[:, subsets], 1, 0)  # (C, r, r - 1)
    if r == 3:
        return np.cross(mats[:, :, 0], mats[:, :, 1])
    normals = np.empty((mats.shape[0], r))
    for i in range(r):
        normals[:, i] = (-1.0) ** i * np.linalg.det(np.delete(mats, i, axis=1))
    return normals


def _hyperplane_normals(g: NDArray[np.float64], limit: int | None = None) -> NDArray[np.float64]:
    """Distinct unit facet normals (one of each +/- pair) of c + g[-1,1]^m, g (r, m) of rank r."""
    r, m = g.shape
    if r == 1:
        return np.ones((1, 1))
    lengths = np.linalg.norm(g, axis=0)
    found: list[NDArray[np.float64]] = []
    seen: set[bytes] = set()
    for subsets in _subsets(m, r - 1, limit):
        normals = _cross_normals(g, subsets)
        norms = np.linalg.norm(normals, axis=1)
        spans = norms > RANK_TOLERANCE * np.prod(lengths[subsets], axis=1)
        units = normals[spans] / norms[spans, None]
        kappa = norms[spans] / np.prod(lengths[subsets[spans]], axis=1)
        in_plane = np.abs(units @ g) <= _coplanar_sine(kappa)[:, None] * lengths
        in_plane[np.arange(units.shape[0])[:, None], subsets[spans]] = True  # by construction
        generic = in_plane.sum(axis=1) == r - 1
        found.append(units[generic])
        for row in np.flatnonzero(~generic):
            key = np.packbits(in_plane[row]).tobytes()
            if key not in seen:
                seen.add(key)
                found.append(units[row : row + 1])
    return np.concatenate(found) if found else np.zeros((0, r))


def _abs_dot_sums(units: NDArray[np.float64], g: NDArray[np.float64]) -> NDArray[np.float64]:
    """sum_k |n.g_k| for each row n of ``units`` (F, r), g (r, m): the support offsets,
    in batches of :data:`_BATCH` rows so that memory stays (batch, m), not (F, m)."""
    return np.concatenate(
        [np.abs(units[start : start + _BATCH] @ g).sum(axis=1) for start in range(0, units.shape[0], _BATCH)]
        or [np.zeros(0)]
    )


def _lp_gauge(g: NDArray[np.float64], y: NDArray[np.float64]) -> float:
    """max t such that t y is in g[-1, 1]^m, y != 0, by an LP (HiGHS simplex)."""
    r, m = g.shape
    cost = np.zeros(m + 1)
    cost[-1] = -1.0
    equality = np.hstack([g, -y[:, None]])
    bounds = [(-1.0, 1.0)] * m + [(0.0, None)]
    result = linprog(cost, A_eq=equality, b_eq=np.zeros(r), bounds=bounds, method='highs-ds')
    if result.status != 0:
        raise ModelError(f'membership LP failed: {result.message}')
    return float(result.x[-1])


def _cycle_signs(s: int) -> NDArray[np.int8]:
    """(2s, s) sign vectors of the 2s vertices of a 2-D zonotope in cyclic order, its
    generators sorted by angle in [0, pi): start at all -1, flip one generator at a time."""
    j = np.arange(2 * s)[:, None]
    t = np.arange(s)[None, :]
    first_half = np.where(t < j, 1, -1)
    second_half = np.where(t < j - s, -1, 1)
    return np.where(j <= s, first_half, second_half).astype(np.int8)


def _polygon_signs(
    g: NDArray[np.float64], members: NDArray[np.int64], normals: NDArray[np.float64]
) -> tuple[NDArray[np.int8], NDArray[np.float64]]:
    """Polygons of B planes holding s generators each.

    Args:
        g: (3, m) generators.
        members: (B, s) generator indices in each plane.
        normals: (B, 3) unit plane normals.

    Returns:
        ((B, 2s, s) sign vectors of the polygon vertices in cyclic order,
         (B,) polygon areas).
    """
    b, s = members.shape
    sub = np.moveaxis(g[:, members], 0, 2)  # (B, s, 3)
    e1 = sub[:, 0] / np.linalg.norm(sub[:, 0], axis=1)[:, None]
    e2 = np.cross(normals, e1)
    x = np.einsum('bsk,bk->bs', sub, e1)
    y = np.einsum('bsk,bk->bs', sub, e2)
    angles = np.arctan2(y, x)  # (-pi, pi]
    flips = np.where((angles >= 0.0) & (angles < np.pi), 1, -1).astype(np.int8)
    order = np.argsort(np.mod(angles, np.pi), axis=1, kind='stable')
    rank = np.argsort(order, axis=1)
    signs = _cycle_signs(s)[:, rank]  # (2s, B, s)
    signs = np.moveaxis(signs, 1, 0) * flips[:, None, :]
    i, j = np.triu_indices(s, 1)
    area = 4.0 * np.abs(x[:, i] * y[:, j] - y[:, i] * x[:, j]).sum(axis=1)
    return signs, area


def _solid_faces(c: NDArray[np.float64], g: NDArray[np.float64]) -> Faces3D:
    """Faces of a full-dimensional 3-D zonotope by generator-pair enumeration.

    Every plane spanned by two generators carries two facets (+n and -n); a facet is the
    2-D zonotope of the generators in that plane, translated by the others' signs.
    """
    m = g.shape[1]
    lengths = np.linalg.norm(g, axis=0)
    first, second = np.triu_indices(m, 1)
    cross = np.cross(g[:, first].T, g[:, second].T)
    cross_norm = np.sqrt(np.einsum('pk,pk->p', cross, cross))
    units = cross / cross_norm[:, None]
    dots = units @ g  # (P, m)
    sines = cross_norm / (lengths[first] * lengths[second])
    in_plane = np.abs(dots) <= _coplanar_sine(sines)[:, None] * lengths
    pairs = np.arange(first.size)
    in_plane[pairs, first] = in_plane[pairs, second] = True  # by construction
    rep, plane_sets = _coplanar_planes(m, first, second, sines, in_plane)
    counts = plane_sets.sum(axis=1)

    sign_blocks: list[NDArray[np.int8]] = []
    sizes: list[NDArray[np.int64]] = []
    normals: list[NDArray[np.float64]] = []
    weights: list[NDArray[np.float64]] = []  # area * (h - n.c) per facet
    abs_sums: list[NDArray[np.float64]] = []  # h - n.c = sum_k |n.g_k| per facet
    for s in np.unique(counts):
        sets = plane_sets[counts == s]
        rows = rep[counts == s]
        members = np.nonzero(sets)[1].reshape(rows.size, s)
        poly, area = _polygon_signs(g, members, units[rows])
        outside = np.where(sets, 0, np.sign(dots[rows])).astype(np.int8)
        abs_sum = np.where(sets, 0.0, np.abs(dots[rows])).sum(axis=1)
        for side in (1, -1):
            block = np.repeat((side * outside)[:, None, :], 2 * s, axis=1)  # (B, 2s, m)
            block[np.arange(rows.size)[:, None, None], np.arange(2 * s)[None, :, None], members[:, None, :]] = poly
            sign_blocks.append(block.reshape(-1, m))
            sizes.append(np.full(rows.size, 2 * s))
            normals.append(side * units[rows])
            weights.append(area * abs_sum)
            abs_sums.append(abs_sum)
    signs = np.concatenate(sign_blocks)
    normal = np.concatenate(normals)
    packed = np.packbits(signs > 0, axis=1)
    keys = np.ascontiguousarray(packed).view(np.dtype((np.void, packed.shape[1]))).ravel()
    _, first_seen, inverse = np.unique(keys, return_index=True, return_inverse=True)
    vertices = c + signs[first_seen].astype(float) @ g.T
    bounds = np.concatenate([[0], np.cumsum(np.concatenate(sizes))])
    facets = np.split(inverse.astype(np.int64), bounds[1:-1])
    volume = float(np.concatenate(weights).sum() / 3.0)
    return Faces3D(vertices, normal, normal @ c + np.concatenate(abs_sums), facets, volume, 3)


def _coplanar_planes(
    m: int,
    first: NDArray[np.int64],
    second: NDArray[np.int64],
    sines: NDArray[np.float64],
    in_plane: NDArray[np.bool_],
) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Distinct planes among the generator pairs.

    ``in_plane[p]`` is the set of generators in the plane of pair p, decided with a
    tolerance, so nearly coplanar generators can be classified differently from
    different pairs. Pairs inside one pair's set belong to one plane (connected
    components, linked through well-conditioned pairs only); a plane's set is the union
    of its pairs' sets and its normal that of its best-conditioned pair. A sliver pair
    joins a plane holding both its generators; the other slivers make one plane per
    distinct set.

    Returns:
        (defining pair of each plane (Q,), generators in each plane (Q, m)).
    """
    n_pairs = first.size
    counts = in_plane.sum(axis=1)
    sliver = sines < SLIVER_KAPPA
    multi = np.flatnonzero((counts > 2) & ~sliver)
    if multi.size == 0 and not np.any(sliver & (counts > 2)):
        return np.arange(n_pairs), in_plane
    multi = multi[np.argsort(-sines[multi], kind='stable')]
    packed = np.packbits(in_plane[multi], axis=1)
    keys = np.ascontiguousarray(packed).view(np.dtype((np.void, packed.shape[1]))).ravel()
    distinct = multi[np.unique(keys, return_index=True)[1]]  # the best pair of each set
    pair_index = np.full((m, m), -1, dtype=np.int64)
    pair_index[first, second] = np.arange(n_pairs)
    heads, tails = [np.zeros(0, dtype=np.int64)], [np.zeros(0, dtype=np.int64)]
    consistent = True  # every pair inside a set sees that same set: the sets are the planes
    for s in np.unique(counts[distinct]):
        rows = distinct[counts[distinct] == s]
        members = np.nonzero(in_plane[rows])[1].reshape(rows.size, s)
        a, b = np.triu_indices(s, 1)
        inside = pair_index[members[:, a], members[:, b]]  # (B, s(s-1)/2)
        same = np.all(in_plane[inside] == in_plane[rows][:, None, :], axis=2)
        consistent = consistent and bool(np.all(same | sliver[inside]))
        keep = ~sliver[inside.ravel()]
        heads.append(np.repeat(rows, a.size)[keep])
        tails.append(inside.ravel()[keep])
    head, tail = np.concatenate(heads), np.concatenate(tails)
    joined = np.unique(np.concatenate([head, tail]))
    if consistent:
        cluster_reps, cluster_sets = distinct, in_plane[distinct]
    else:
        local = np.searchsorted(joined, np.concatenate([head, tail]))
        graph = coo_matrix(
            (np.ones(head.size), (local[: head.size], local[head.size :])), shape=(joined.size, joined.size)
        )
        _, labels = connected_components(graph, directed=False)
        order = np.lexsort((-sines[joined], labels))
        starts = np.flatnonzero(np.r_[True, labels[order][1:] != labels[order][:-1]])
        cluster_sets = np.maximum.reduceat(in_plane[joined[order]].astype(np.uint8), starts, axis=0).astype(bool)
        cluster_reps = joined[order[starts]]
    alone = np.ones(n_pairs, dtype=bool)
    alone[joined] = False
    slivers = np.flatnonzero(alone & sliver)
    if slivers.size and cluster_sets.size:  # a sliver inside a plane's set is part of that facet
        holds = cluster_sets[:, first[slivers]] & cluster_sets[:, second[slivers]]  # (Q, S)
        alone[slivers[np.any(holds, axis=0)]] = False
    # the remaining slivers holding other generators: one plane per distinct set
    grouped = np.flatnonzero(alone & sliver & (counts > 2))
    grouped = grouped[np.argsort(-sines[grouped], kind='stable')]
    packed = np.packbits(in_plane[grouped], axis=1)
    keys = np.ascontiguousarray(packed).view(np.dtype((np.void, packed.shape[1]))).ravel()
    sliver_reps = grouped[np.unique(keys, return_index=True)[1]]
    alone[grouped] = False
    reps = np.concatenate([np.flatnonzero(alone), cluster_reps, sliver_reps])
    return reps, np.concatenate([in_plane[alone], cluster_sets, in_plane[sliver_reps]])


def _flat_faces(c: NDArray[np.float64], g: NDArray[np.float64], basis: NDArray[np.float64]) -> Faces3D:
    """A planar zonotope in R^3: its polygon, edges as facets in the plane, volume 0."""
    normal = np.cross(basis[:, 0], basis[:, 1])
    poly, _ = _polygon_signs(g, np.arange(g.shape[1])[None, :], normal[None, :])
    vertices = c + poly[0].astype(float) @ g.T
    nxt = np.roll(np.arange(vertices.shape[0]), -1)
    edges = vertices[nxt] - vertices
    outward = np.cross(edges, normal)
    centre_side = np.einsum('ij,ij->i', outward, c - vertices)
    outward = np.where(centre_side[:, None] > 0, -outward, outward)
    outward /= np.linalg.norm(outward, axis=1)[:, None]
    offsets = np.einsum('ij,ij->i', outward, vertices)
    facets = [np.array([i, j], dtype=np.int64) for i, j in zip(range(vertices.shape[0]), nxt, strict=False)]
    return Faces3D(vertices, outward, offsets, facets, 0.0, 2)

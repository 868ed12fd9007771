"""3D gate (beyond the paper): a proposal whose lifted points cannot fit the object is not it.

The observed points of an object are a subset of its surface, so (up to noise and stray
pixels) their largest pairwise distance is at most the model's diameter. A proposal much
*larger* than the object (two objects merged, a piece of table) fails; a much *smaller* one
passes, since it can be an occluded instance.

The same holds across the line of sight: seen along a direction v, the points project
(orthographically, onto the plane normal to v) inside the object's projection, so the
*width* of their projection (the smallest distance between two parallel lines enclosing it)
is at most the object's width seen along v, hence at most the object's largest width over
all view directions (:func:`max_silhouette_width`). A wide proposal cannot be a slim object
even where the diameter allows it (a box face is not a bottle).
"""

from __future__ import annotations

import numpy as np

from zeropose.geometry.checks import check_shape

_MAX_POINTS = 4096  # hull vertices compared pairwise
_MAX_HULL_INPUT = 20000  # points given to the hull (an even stride over larger sets)


def _max_pairwise_distance(points: np.ndarray) -> float:
    """Largest distance between two of points (N, 3) float64, via the convex hull.

    Exact up to N = 20,000 points with at most 4,096 hull vertices; larger sets are thinned by
    an even stride first (a lower bound then, off by about the point spacing).
    """
    if len(points) < 2:
        return 0.0
    if len(points) > _MAX_HULL_INPUT:
        points = points[np.linspace(0, len(points) - 1, _MAX_HULL_INPUT).astype(np.int64)]
    from scipy.spatial import ConvexHull
    from scipy.spatial.distance import pdist

    cand = points
    if len(points) > 64:
        try:
            cand = points[ConvexHull(points).vertices]
        except Exception:  # degenerate (planar / collinear) sets: QJ joggles them
            try:
                cand = points[ConvexHull(points, qhull_options="QJ").vertices]
            except Exception:
                cand = points
    if len(cand) > _MAX_POINTS:
        cand = cand[np.linspace(0, len(cand) - 1, _MAX_POINTS).astype(np.int64)]
    return float(pdist(cand).max())


def trim_outliers(
    points_cam_mm: np.ndarray,
    quantile: float = 0.95,
    outlier_factor: float = 3.0,
    max_outlier_fraction: float = 0.15,
) -> np.ndarray:
    """Robust core of a point set: (N, 3) float -> (K, 3) float64, K <= N.

    Two steps around the coordinate-wise median c (robust while stray points are < 50%):
    drop far strays (flying pixels, background bleeding into a mask): points farther from c
    than ``outlier_factor`` times the median distance, but never more than
    ``max_outlier_fraction`` of the points (a bigger far cluster is a second object, not
    strays); then keep the ``quantile`` closest of the rest (sensor noise at the rim).
    """
    pts = check_shape("points_cam_mm", points_cam_mm, (None, 3)).astype(np.float64)
    if not 0.0 < quantile <= 1.0:
        raise ValueError(f"quantile must be in (0, 1], got {quantile}")
    if outlier_factor <= 0:
        raise ValueError(f"outlier_factor must be > 0, got {outlier_factor}")
    if not 0.0 <= max_outlier_fraction < 1.0:
        raise ValueError(f"max_outlier_fraction must be in [0, 1), got {max_outlier_fraction}")
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) < 3:
        return pts
    c = np.median(pts, axis=0)
    d = np.linalg.norm(pts - c, axis=1)
    far = max(outlier_factor * float(np.median(d)), float(np.quantile(d, 1.0 - max_outlier_fraction)))
    pts = pts[d <= far]
    c = np.median(pts, axis=0)
    d = np.linalg.norm(pts - c, axis=1)
    return pts[d <= np.quantile(d, quantile)]


def robust_extent_mm(
    points_cam_mm: np.ndarray,
    quantile: float = 0.95,
    outlier_factor: float = 3.0,
    max_outlier_fraction: float = 0.15,
) -> float:
    """Largest pairwise distance (mm) of the robust core (see ``trim_outliers``) of points (N, 3)."""
    return _max_pairwise_distance(trim_outliers(points_cam_mm, quantile, outlier_factor, max_outlier_fraction))


class ProposalExtent:
    """One proposal's lifted points (N, 3) float mm, judged against one or more diameters
    (``fits``) and widest views (``fits_width``).

    The robust core (see ``trim_outliers``) is made once. Most judgements are then settled by
    its bounding box alone: the largest pairwise distance is at least the box's longest side
    and at most its diagonal; only a limit in between needs the convex hull (computed once,
    on first need). The answers are those of comparing :func:`robust_extent_mm` with the
    limit (the box shortcut is used only where that function is exact: <= 4,096 points, and
    with a 1e-9 relative margin for rounding).
    """

    def __init__(
        self,
        points_cam_mm: np.ndarray,
        quantile: float = 0.95,
        outlier_factor: float = 3.0,
        max_outlier_fraction: float = 0.15,
    ) -> None:
        pts = check_shape("points_cam_mm", points_cam_mm, (None, 3))
        # fewer than 3 finite points: nothing to judge, every diameter fits
        self._judged = int(np.all(np.isfinite(pts), axis=1).sum()) >= 3
        self._core = trim_outliers(pts, quantile, outlier_factor, max_outlier_fraction) if self._judged else pts[:0]
        self._extent: float | None = None
        self._width: float | None = None
        self._flat: np.ndarray | None = None
        self._depth: float | None = None
        self._side = self._diagonal = 0.0
        self._box_ok = 2 <= len(self._core) <= _MAX_POINTS
        if self._box_ok:
            span = self._core.max(axis=0) - self._core.min(axis=0)
            self._side, self._diagonal = float(span.max()), float(np.sqrt((span * span).sum()))

    def _silhouette(self) -> np.ndarray:
        """The core seen along its line of sight, (K, 2) float64 mm (made once)."""
        if self._flat is None:
            self._flat = _silhouette_points(self._core)
        return self._flat

    @property
    def width_mm(self) -> float:
        """:func:`silhouette_width_mm` of the robust core (0 when there is nothing to judge)."""
        if self._width is None:
            self._width = min_width_2d(self._silhouette()) if self._judged else 0.0
        return self._width

    def fits_width(self, width_mm: float, tolerance: float = 0.2, margin_mm: float = 0.0) -> bool:
        """Whether the core's silhouette width is at most ``width_mm * (1 + tolerance) +
        margin_mm`` (``width_mm``: an object's :func:`max_silhouette_width`; ``margin_mm``: an
        absolute allowance, e.g. for the mask's pixel quantisation, which a slim object's
        relative tolerance does not cover); True when there is nothing to judge. A silhouette
        whose bounding box has a short enough side passes without its hull (the width is at
        most that side: the same answers)."""
        if not np.isfinite(width_mm) or width_mm < 0:
            raise ValueError(f"width_mm must be finite and >= 0, got {width_mm}")
        if tolerance < 0:
            raise ValueError(f"tolerance must be >= 0, got {tolerance}")
        if not np.isfinite(margin_mm) or margin_mm < 0:
            raise ValueError(f"margin_mm must be finite and >= 0, got {margin_mm}")
        if not self._judged:
            return True
        limit = width_mm * (1.0 + tolerance) + margin_mm
        if self._width is None:
            flat = self._silhouette()
            if len(flat) and float((flat.max(axis=0) - flat.min(axis=0)).min()) <= limit * (1.0 - 1e-9):
                return True
        return self.width_mm <= limit

    @property
    def depth_mm(self) -> float:
        """Median distance along z (mm) of the robust core (0 when there is nothing to judge)."""
        if self._depth is None:
            self._depth = float(np.median(self._core[:, 2])) if self._judged and len(self._core) else 0.0
        return self._depth

    @property
    def extent_mm(self) -> float:
        """:func:`robust_extent_mm` of the points (0 when there is nothing to judge)."""
        if self._extent is None:
            self._extent = _max_pairwise_distance(self._core) if self._judged else 0.0
        return self._extent

    def at_most(self, limit_mm: float) -> bool:
        """Whether the robust extent is <= ``limit_mm`` (True when there is nothing to judge)."""
        if not self._judged:
            return True
        if self._box_ok and self._extent is None:
            if self._diagonal <= limit_mm * (1.0 - 1e-9):
                return True
            if self._side > limit_mm * (1.0 + 1e-9):
                return False
        return self.extent_mm <= limit_mm

    def fits(self, diameter_mm: float, tolerance: float = 0.2) -> bool:
        """See :func:`fits_in_diameter`."""
        if not np.isfinite(diameter_mm) or diameter_mm <= 0:
            raise ValueError(f"diameter_mm must be finite and > 0, got {diameter_mm}")
        if tolerance < 0:
            raise ValueError(f"tolerance must be >= 0, got {tolerance}")
        return self.at_most(diameter_mm * (1.0 + tolerance))


def fits_in_diameter(
    points_cam_mm: np.ndarray,
    diameter_mm: float,
    tolerance: float = 0.2,
    quantile: float = 0.95,
    outlier_factor: float = 3.0,
    max_outlier_fraction: float = 0.15,
) -> bool:
    """Whether a proposal's lifted points (N, 3) float mm can belong to an object of this diameter.

    True when the robust extent (see ``trim_outliers``) is at most ``diameter_mm * (1 +
    tolerance)``. Small extents always pass (occlusion); fewer than 3 finite points pass
    (nothing to judge). To judge one proposal against several objects, make one
    :class:`ProposalExtent` and call its ``fits``.
    """
    return ProposalExtent(points_cam_mm, quantile, outlier_factor, max_outlier_fraction).fits(diameter_mm, tolerance)


def min_width_2d(points_2d: np.ndarray) -> float:
    """Width of points (N, 2) float: the smallest distance between two parallel lines that
    enclose them (0 for fewer than 3 points or collinear ones). Exact (hull edges)."""
    p = check_shape("points_2d", points_2d, (None, 2)).astype(np.float64)
    if len(p) < 3:
        return 0.0
    from scipy.spatial import ConvexHull

    try:
        hull = p[ConvexHull(p).vertices]
    except Exception:  # collinear or coincident points: no area, width 0
        return 0.0
    edges = np.roll(hull, -1, axis=0) - hull
    normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1)
    length = np.linalg.norm(normals, axis=1)
    keep = length > 0
    normals = normals[keep] / length[keep, None]
    # the minimum-width strip has one side on a hull edge: per edge, the farthest vertex
    dist = np.abs(np.einsum("evk,ek->ev", hull[None, :, :] - hull[keep][:, None, :], normals))
    return float(dist.max(axis=1).min())


def _plane_basis(direction: np.ndarray) -> np.ndarray:
    """(3, 2) orthonormal basis of the plane normal to ``direction`` (3,)."""
    v = direction / np.linalg.norm(direction)
    a = np.array([1.0, 0.0, 0.0]) if abs(v[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(v, a)
    e1 /= np.linalg.norm(e1)
    return np.stack([e1, np.cross(v, e1)], axis=1)


def _silhouette_points(pts: np.ndarray) -> np.ndarray:
    """Points (N, 3) float64 projected on the plane normal to the ray to their centroid: (N, 2)
    ((0, 2) for fewer than 3 points or a centroid at the origin)."""
    if len(pts) < 3:
        return np.zeros((0, 2))
    c = pts.mean(axis=0)
    if not np.linalg.norm(c) > 0:
        return np.zeros((0, 2))
    return pts @ _plane_basis(c)


def silhouette_width_mm(points_cam_mm: np.ndarray) -> float:
    """Width (mm) of points (N, 3) float (camera frame, mm) seen along the ray to their centroid."""
    pts = check_shape("points_cam_mm", points_cam_mm, (None, 3)).astype(np.float64)
    return min_width_2d(_silhouette_points(pts))


def max_silhouette_width(model_points: np.ndarray, num_views: int = 300) -> float:
    """The object's largest width (mm) over ``num_views`` view directions (a Fibonacci
    half-sphere: v and -v see the same width) of its surface samples (N, 3) float mm.

    A sampled maximum: at most the true one, by a little for smooth shapes (use a tolerance)."""
    pts = check_shape("model_points", model_points, (None, 3)).astype(np.float64)
    if num_views < 1:
        raise ValueError(f"num_views must be >= 1, got {num_views}")
    if len(pts) < 3:
        return 0.0
    from scipy.spatial import ConvexHull

    try:  # the projection of the hull's vertices has the hull of the projection
        pts = pts[ConvexHull(pts).vertices]
    except Exception:
        pass
    i = np.arange(num_views) + 0.5
    z = i / num_views
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (1.0 + np.sqrt(5.0)) * i
    dirs = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    return max(min_width_2d(pts @ _plane_basis(v)) for v in dirs)

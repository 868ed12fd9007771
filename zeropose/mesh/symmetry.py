"""Geometric symmetry detection: continuous axes (bodies of revolution) and discrete rotations.

A rigid transform ``T`` is accepted as a symmetry when, for points sampled on the surface,
the transformed points lie on the original surface: the ``quantile`` of their distances to
the mesh is at most ``tolerance * diameter``. Only rotations about axes through the surface
area centroid are tried (every symmetry of a shape fixes that point); candidate axes are the
model's x, y, z axes and the principal axes of the surface's second moment. Geometry only:
a texture or colour pattern that breaks a symmetry is not looked at.

Known gaps: axes that are neither coordinate nor principal axes (e.g. the 3-fold axis of a
tilted prism whose moments are isotropic) can be missed; mirror symmetries are not reported
(they are not rigid motions).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zeropose.mesh.sampling import sample_triangles, surface_moments


@dataclass(frozen=True)
class SymmetryConfig:
    """Settings of ``detect_symmetries``.

    tolerance: accepted surface deviation as a fraction of the diameter.
    quantile: which quantile of the per-point deviations must be within tolerance.
    num_samples: surface points tested per candidate transform.
    seed: seed of the surface sampling.
    continuous_angles_deg: angles that all must pass for an axis to count as continuous.
    discrete_orders: rotation orders n (angle 360/n) tried per axis, the largest passing wins.
    max_group_size: cap on the number of discrete symmetries (the group generated).
    """

    tolerance: float = 0.01
    quantile: float = 0.99
    num_samples: int = 2000
    seed: int = 0
    continuous_angles_deg: tuple[float, ...] = (23.0, 67.0, 101.0, 137.0, 191.0, 251.0, 313.0)
    discrete_orders: tuple[int, ...] = (8, 6, 5, 4, 3, 2)
    max_group_size: int = 60


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec(axis * angle).as_matrix()
    return _snap(R, 1e-12)


def _snap(a: np.ndarray, eps: float) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    for target in (0.0, 1.0, -1.0):
        a[np.abs(a - target) < eps] = target
    return a


class _SurfaceTest:
    """Checks candidate rotations about ``center`` against the mesh surface."""

    def __init__(self, vertices, faces, center, tol, config: SymmetryConfig) -> None:
        try:
            import open3d as o3d
        except ImportError as exc:  # pragma: no cover - open3d is a core dependency
            raise ImportError("symmetry detection needs open3d: pip install open3d-cpu==0.20.0") from exc
        self._o3d = o3d
        self.center = center
        self.tol = tol
        self.quantile = config.quantile
        # work relative to the centre, in float32 for open3d
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(
            o3d.core.Tensor(np.ascontiguousarray(vertices - center, dtype=np.float32)),
            o3d.core.Tensor(np.ascontiguousarray(faces, dtype=np.uint32)),
        )
        self.points = sample_triangles(vertices, faces, config.num_samples, config.seed) - center

    def accepts(self, R: np.ndarray) -> bool:
        q = np.ascontiguousarray(self.points @ R.T, dtype=np.float32)
        d = self.scene.compute_distance(self._o3d.core.Tensor(q)).numpy()
        return bool(np.quantile(d, self.quantile) <= self.tol)


def _candidate_axes(second_moment: np.ndarray) -> list[np.ndarray]:
    axes = [np.eye(3)[i] for i in range(3)]
    _, vecs = np.linalg.eigh(second_moment)
    for k in range(3):
        axes.append(vecs[:, k])
    unique: list[np.ndarray] = []
    for a in axes:
        a = _canonical_axis(a)
        if all(abs(float(a @ u)) < np.cos(np.radians(2.0)) for u in unique):
            unique.append(a)
    return unique


def _canonical_axis(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    a = a / np.linalg.norm(a)
    a = _snap(a, 1e-9)
    a = a / np.linalg.norm(a)
    if a[int(np.argmax(np.abs(a)))] < 0:
        a = -a
    return a


def _transform(R: np.ndarray, center: np.ndarray, scale: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    t = center - R @ center
    t[np.abs(t) < 1e-9 * scale] = 0.0
    T[:3, 3] = t
    return T


def _close_group(generators: list[np.ndarray], limit: int) -> list[np.ndarray]:
    """All products of the generator rotations (3, 3), identity included, up to ``limit``."""
    group = [np.eye(3)]
    frontier = [np.eye(3)]
    while frontier and len(group) <= limit:
        new = []
        for A in frontier:
            for G in generators:
                P = _snap(G @ A, 1e-9)
                if all(np.abs(P - Q).max() > 1e-6 for Q in group):
                    group.append(P)
                    new.append(P)
        frontier = new
    return group


def _angle(R: np.ndarray) -> float:
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))


def detect_symmetries(
    mesh, config: SymmetryConfig | None = None, *, diameter: float | None = None
) -> tuple[tuple, tuple]:
    """Detect rigid symmetries of a triangle mesh (mm, its own frame).

    mesh: trimesh.Trimesh (vertices (V, 3) float, faces (F, 3) int) with non-zero area.
    diameter: the model's diameter in mm if known (else the bounding-box diagonal is used).
    Returns ``(discrete, continuous)`` in the types of ``ModelInfo``: a tuple of (4, 4)
    float64 transforms (identity excluded) and a tuple of ``{"axis", "offset"}`` dicts.
    With a continuous axis, the discrete part holds at most one 180-degree flip about a
    perpendicular axis (the BOP convention for e.g. a cylinder).
    """
    config = config or SymmetryConfig()
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(
            f"mesh must have (V, 3) vertices and (F, 3) faces, got {vertices.shape} and {faces.shape}"
        )
    scale = float(diameter) if diameter else float(np.linalg.norm(vertices.max(0) - vertices.min(0)))
    _, center, second = surface_moments(vertices, faces)
    center = center.copy()
    center[np.abs(center) < 1e-9 * scale] = 0.0
    test = _SurfaceTest(vertices, faces, center, config.tolerance * scale, config)
    axes = _candidate_axes(second)

    continuous: list[np.ndarray] = []
    for a in axes:
        if any(abs(float(a @ b)) > np.cos(np.radians(10.0)) for b in continuous):
            continue  # a near-duplicate of an axis already found (coordinate axes come first)
        if all(test.accepts(_rotation(a, np.radians(t))) for t in config.continuous_angles_deg):
            continuous.append(a)
    if len(continuous) >= 2:  # two rotation axes: a sphere; report the model's x, y, z axes
        continuous = [np.eye(3)[i] for i in range(3)]
    if continuous:
        cont = []
        for a in continuous:
            offset = center - float(center @ a) * a
            offset[np.abs(offset) < 1e-9 * scale] = 0.0
            cont.append({"axis": a, "offset": offset})
        discrete: list[np.ndarray] = []
        if len(continuous) == 1:
            a = continuous[0]
            perp = [b for b in axes if abs(float(a @ b)) < 1e-6]
            e = np.eye(3)[int(np.argmin(np.abs(a)))]
            perp.append(_canonical_axis(np.cross(a, e)))
            for b in perp:
                R = _rotation(b, np.pi)
                if test.accepts(R):
                    discrete.append(_transform(R, center, scale))
                    break
        return tuple(discrete), tuple(cont)

    generators = []
    for a in axes:
        for n in config.discrete_orders:
            R = _rotation(a, 2.0 * np.pi / n)
            if test.accepts(R):
                generators.append(R)
                break
    if not generators:
        return (), ()
    group = _close_group(generators, config.max_group_size)
    members = [R for R in group[1:] if test.accepts(R)][: config.max_group_size]
    members.sort(key=lambda R: (round(_angle(R), 9), tuple(np.round(R.reshape(-1), 9))))
    return tuple(_transform(R, center, scale) for R in members), ()


__all__ = ["SymmetryConfig", "detect_symmetries"]

"""Stable resting orientations of a rigid body on a plane (quasi-static, from its convex hull)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zeropose.geometry.checks import check_shape


@dataclass(frozen=True)
class RestingPoses:
    """Faces of the convex hull a body can rest on.

    normals: (P, 3) float64 outward unit normals (in the body frame) of the resting facets.
    probs: (P,) float64 probabilities (solid angle the facet subtends from the centre of
      mass, renormalised over the stable facets); sums to 1.
    """

    normals: np.ndarray
    probs: np.ndarray


def _solid_angles(tris: np.ndarray, c: np.ndarray) -> np.ndarray:
    a, b, d = tris[:, 0] - c, tris[:, 1] - c, tris[:, 2] - c
    la, lb, ld = (np.linalg.norm(x, axis=1) for x in (a, b, d))
    num = np.abs(np.einsum("ij,ij->i", a, np.cross(b, d)))
    den = la * lb * ld + np.einsum("ij,ij->i", a, b) * ld + np.einsum("ij,ij->i", a, d) * lb + np.einsum("ij,ij->i", b, d) * la
    return 2.0 * np.arctan2(num, den)


def resting_poses(vertices: np.ndarray) -> RestingPoses:
    """Stable resting facets of the convex hull of ``vertices`` (N, 3) float mm.

    A hull facet (coplanar hull triangles) is stable when the centre of mass (the hull's
    volume centroid, i.e. a solid body of uniform density) projects inside it.
    """
    import trimesh

    v = check_shape("vertices", vertices, (None, 3)).astype(np.float64)
    hull = trimesh.convex.convex_hull(v)
    tris = np.asarray(hull.triangles)
    normals = np.asarray(hull.face_normals)
    c = np.asarray(hull.center_mass, dtype=np.float64)
    label = np.arange(len(tris))
    for k, facet in enumerate(hull.facets):
        label[facet] = len(tris) + k
    # projection of c on each triangle's plane, inside-triangle test (barycentric)
    p = c[None] - np.einsum("ij,ij->i", c[None] - tris[:, 0], normals)[:, None] * normals
    e0, e1, e2 = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0], p - tris[:, 0]
    d00, d01, d11 = (np.einsum("ij,ij->i", x, y) for x, y in ((e0, e0), (e0, e1), (e1, e1)))
    d20, d21 = np.einsum("ij,ij->i", e2, e0), np.einsum("ij,ij->i", e2, e1)
    den = d00 * d11 - d01 * d01
    den = np.where(np.abs(den) > 1e-18, den, np.inf)
    bv = (d11 * d20 - d01 * d21) / den
    bw = (d00 * d21 - d01 * d20) / den
    inside = (bv >= -1e-9) & (bw >= -1e-9) & (bv + bw <= 1 + 1e-9)
    omega = _solid_angles(tris, c)
    groups, inv = np.unique(label, return_inverse=True)
    stable = np.zeros(len(groups), dtype=bool)
    np.logical_or.at(stable, inv, inside)
    weight = np.zeros(len(groups))
    np.add.at(weight, inv, omega)
    area = np.asarray(hull.area_faces)
    n_sum = np.zeros((len(groups), 3))
    np.add.at(n_sum, inv, normals * area[:, None])
    keep = stable & (weight > 0)
    if not np.any(keep):  # degenerate: rest on the largest-area facet
        keep = weight == weight.max()
    n = n_sum[keep]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    w = weight[keep] / weight[keep].sum()
    order = np.lexsort((n[:, 2], n[:, 1], n[:, 0], -w))  # deterministic order
    return RestingPoses(normals=n[order], probs=w[order])


def rotation_to_rest(normal: np.ndarray, yaw_rad: float) -> np.ndarray:
    """(3, 3) rotation taking body-frame ``normal`` (3,) to world -z, then turning by ``yaw_rad`` about z."""
    n = check_shape("normal", normal, (3,)).astype(np.float64)
    n = n / np.linalg.norm(n)
    target = np.array([0.0, 0.0, -1.0])
    axis = np.cross(n, target)
    s, cth = np.linalg.norm(axis), float(n @ target)
    if s < 1e-12:
        R = np.eye(3) if cth > 0 else np.diag([1.0, -1.0, -1.0])
    else:
        k = axis / s
        Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        R = np.eye(3) + s * Kx + (1 - cth) * (Kx @ Kx)
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return Rz @ R


__all__ = ["RestingPoses", "resting_poses", "rotation_to_rest"]

"""One synthetic scene: the objects' instances, distractors and support, posed in the world."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zeropose.synth.config import SceneConfig
from zeropose.synth.models import SynthObject
from zeropose.synth.placement import Body, Layout, layout_scene
from zeropose.synth.primitives import make_bin, make_distractor, make_table
from zeropose.synth.stable import resting_poses

MAX_ITEMS = 254  # the renderer's instance map holds 255 ids


@dataclass(frozen=True, eq=False)
class SceneItem:
    """A mesh in the scene. mesh: CadModel or trimesh (mm); world_from_mesh: (4, 4) float64;
    obj: the SynthObject for GT instances, None for distractors and support."""

    mesh: object
    world_from_mesh: np.ndarray
    obj: SynthObject | None = None


@dataclass(frozen=True, eq=False)
class SynthScene:
    """Items, GT instances first (``num_gt`` of them, ordered by object id), then distractors
    and the support; ``center`` (3,) mm and ``radius`` mm of the region the camera frames."""

    items: tuple[SceneItem, ...]
    num_gt: int
    center: np.ndarray
    radius: float
    layout: Layout


def _distractor_body(key, mesh, seed: int) -> Body:
    import trimesh

    from zeropose.mesh.sampling import sample_triangles

    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    hull = np.asarray(trimesh.convex.convex_hull(v).vertices)
    pts = np.concatenate([hull, sample_triangles(v, f, 1500, seed=seed)])
    d = float(np.linalg.norm(np.ptp(v, axis=0)))
    return Body(key, pts, d, resting_poses(v))


def build_scene(objects: list[SynthObject], cfg: SceneConfig, rng: np.random.Generator) -> SynthScene:
    """Draw which objects appear (and how many instances), distractors, and their layout."""
    import trimesh

    if not objects:
        raise ValueError("build_scene needs at least one object, got 0")
    chosen = list(range(len(objects)))
    if cfg.objects_per_scene is not None and cfg.objects_per_scene < len(objects):
        chosen = sorted(rng.choice(len(objects), size=cfg.objects_per_scene, replace=False).tolist())
    bodies: list[Body] = []
    for oi in chosen:
        o = objects[oi]
        for k in range(int(rng.integers(cfg.instances_per_object[0], cfg.instances_per_object[1] + 1))):
            bodies.append(Body(("obj", oi, k), o.points, o.diameter, o.resting))
    distractors = {}
    for k in range(int(rng.integers(cfg.distractors[0], cfg.distractors[1] + 1))):
        mesh = make_distractor(rng, cfg.distractor_size_mm)
        distractors[k] = mesh
        bodies.append(_distractor_body(("dis", k), mesh, seed=int(rng.integers(2**31))))
    if len(bodies) + 2 > MAX_ITEMS:
        raise ValueError(f"a scene holds at most {MAX_ITEMS - 2} instances and distractors, got {len(bodies)}")
    if not bodies:  # nothing drawn: one instance of the first chosen object
        o = objects[chosen[0]]
        bodies.append(Body(("obj", chosen[0], 0), o.points, o.diameter, o.resting))
    layout = layout_scene(bodies, cfg, rng)

    gt = sorted((p for p in layout.placements if p.key[0] == "obj"), key=lambda p: (objects[p.key[1]].obj_id, p.key[2]))
    items = [SceneItem(objects[p.key[1]].model, p.world_from_body, objects[p.key[1]]) for p in gt]
    items += [SceneItem(distractors[p.key[1]], p.world_from_body) for p in layout.placements if p.key[0] == "dis"]
    half = max(layout.half_x, layout.half_y)
    table = make_table(max(3.0 * half, 1000.0), rng)
    if layout.mode == "bin":
        wall = 12.0
        items.append(SceneItem(make_bin(2 * layout.half_x, 2 * layout.half_y, layout.wall_height, rng, wall_mm=wall), np.eye(4)))
        # 1 mm below the bin floor: coincident faces would z-fight in draw order
        items.append(SceneItem(table, trimesh.transformations.translation_matrix((0.0, 0.0, -wall - 1.0))))
    else:
        items.append(SceneItem(table, np.eye(4)))
    pts = layout.extent_points
    center = 0.5 * (pts.min(0) + pts.max(0))
    radius = float(np.max(np.linalg.norm(pts - center, axis=1)))
    return SynthScene(tuple(items), len(gt), center, radius, layout)


__all__ = ["MAX_ITEMS", "SceneItem", "SynthScene", "build_scene"]

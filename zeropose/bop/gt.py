"""Ground truth of test images, as the evaluation consumes it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from zeropose.geometry.checks import check_shape


@dataclass(frozen=True, eq=False)
class GtInstance:
    """One annotated object instance: ``cam_from_model`` (4, 4) float64 mm, visible fraction."""

    obj_id: int
    cam_from_model: np.ndarray
    visib_fract: float = 1.0

    def __post_init__(self) -> None:
        T = check_shape("cam_from_model", self.cam_from_model, (4, 4)).astype(np.float64)
        T.setflags(write=False)
        object.__setattr__(self, "cam_from_model", T)
        object.__setattr__(self, "obj_id", int(self.obj_id))
        object.__setattr__(self, "visib_fract", float(self.visib_fract))

    @property
    def R(self) -> np.ndarray:
        return self.cam_from_model[:3, :3]

    @property
    def t(self) -> np.ndarray:
        return self.cam_from_model[:3, 3]


@dataclass(frozen=True, eq=False)
class ImageGt:
    """GT of one test image: intrinsics K (3, 3), image size, GT instances in file order."""

    scene_id: int
    im_id: int
    K: np.ndarray
    width: int
    height: int
    instances: tuple[GtInstance, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        K = np.array(self.K, dtype=np.float64)
        if K.shape == (9,):
            K = K.reshape(3, 3)
        check_shape("K", K, (3, 3))
        K.setflags(write=False)
        object.__setattr__(self, "K", K)
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise ValueError(f"image size must be > 0, got {self.width}x{self.height}")
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "instances", tuple(self.instances))


def image_gts_from_scene(
    scene_id: int,
    scene_camera: dict,
    scene_gt: dict,
    scene_gt_info: dict | None,
    im_size: tuple[int, int] | dict,
) -> dict[tuple[int, int], ImageGt]:
    """Build ``{(scene_id, im_id): ImageGt}`` from loaded BOP scene files.

    scene_camera / scene_gt / scene_gt_info: as returned by :mod:`zeropose.bop.dataset`
    loaders (scene_gt_info None = every instance fully visible). im_size: (W, H) for every
    image, or a dict im_id -> (W, H).
    """
    out = {}
    for im_id, gts in scene_gt.items():
        if im_id not in scene_camera:
            raise ValueError(f"scene {scene_id}: image {im_id} has GT but no camera")
        infos = scene_gt_info.get(im_id) if scene_gt_info is not None else None
        if infos is not None and len(infos) != len(gts):
            raise ValueError(f"scene {scene_id} image {im_id}: {len(gts)} GT poses but {len(infos)} GT infos")
        insts = []
        for k, g in enumerate(gts):
            T = np.eye(4)
            T[:3, :3] = g["cam_R_m2c"]
            T[:3, 3] = np.asarray(g["cam_t_m2c"]).reshape(3)
            vis = float(infos[k]["visib_fract"]) if infos is not None else 1.0
            insts.append(GtInstance(obj_id=int(g["obj_id"]), cam_from_model=T, visib_fract=vis))
        w, h = im_size[im_id] if isinstance(im_size, dict) else im_size
        out[(int(scene_id), int(im_id))] = ImageGt(
            scene_id=int(scene_id), im_id=int(im_id), K=scene_camera[im_id]["cam_K"], width=w, height=h, instances=tuple(insts)
        )
    return out

"""BOP results files: BOP19 pose CSV and COCO-style segmentation JSON.

The dataset readers live in :mod:`zeropose.bop.dataset` and are re-exported here.
"""

from __future__ import annotations

import csv
import json
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

from zeropose.bop.dataset import (  # noqa: F401  (re-exported)
    Target,
    depth_path,
    image_size,
    load_depth,
    load_json,
    load_mask,
    load_models_info,
    load_rgb,
    load_scene_camera,
    load_scene_gt,
    load_scene_gt_info,
    load_split_gts,
    load_targets,
    mask_path,
    mask_visib_path,
    model_path,
    rgb_path,
    scene_dir,
)
from zeropose.geometry.checks import check_shape

PathLike = str | Path

CSV_HEADER = ["scene_id", "im_id", "obj_id", "score", "R", "t", "time"]

# Two rows of one image may differ in time by at most this (BOP toolkit's check), seconds.
TIME_TOLERANCE_S = 0.001


@dataclass(frozen=True, eq=False)
class PoseRow:
    """One pose estimate of a BOP19 results CSV.

    R: (3, 3) float64 and t: (3,) float64 mm of ``cam_from_model``; score: confidence
    (higher = better); time: seconds spent on the whole image (-1 = unknown), the same on
    every row of an image.
    """

    scene_id: int
    im_id: int
    obj_id: int
    score: float
    R: np.ndarray
    t: np.ndarray
    time: float = -1.0

    def __post_init__(self) -> None:
        R = np.array(self.R, dtype=np.float64)
        if R.shape == (9,):
            R = R.reshape(3, 3)
        check_shape("R", R, (3, 3))
        t = np.array(self.t, dtype=np.float64)
        if t.size != 3:
            raise ValueError(f"t must have 3 values, got shape {t.shape}")
        t = t.reshape(3)
        for a in (R, t):
            a.setflags(write=False)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)
        for name in ("scene_id", "im_id", "obj_id"):
            object.__setattr__(self, name, int(getattr(self, name)))
        object.__setattr__(self, "score", float(self.score))
        object.__setattr__(self, "time", float(self.time))

    def _key(self) -> tuple:
        return (self.scene_id, self.im_id, self.obj_id, self.score, self.R.tobytes(), self.t.tobytes(), self.time)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, PoseRow) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    @property
    def cam_from_model(self) -> np.ndarray:
        """(4, 4) float64."""
        T = np.eye(4)
        T[:3, :3] = self.R
        T[:3, 3] = self.t
        return T

    @classmethod
    def from_transform(
        cls, scene_id: int, im_id: int, obj_id: int, score: float, cam_from_model: np.ndarray, time: float = -1.0
    ) -> "PoseRow":
        """Build from a ``cam_from_model`` (4, 4) mm."""
        T = check_shape("cam_from_model", cam_from_model, (4, 4))
        return cls(scene_id, im_id, obj_id, score, T[:3, :3], T[:3, 3], time)


def _fmt(x: float) -> str:
    """Shortest text that reads back to the same float64."""
    return repr(float(x))


def check_consistent_times(rows: Iterable, im_key: str = "im_id") -> None:
    """Raise ``ValueError`` when rows of one (scene_id, image) disagree on ``time``."""
    seen: dict[tuple[int, int], float] = {}
    for r in rows:
        key = (r.scene_id, getattr(r, im_key))
        if key in seen and abs(seen[key] - r.time) > TIME_TOLERANCE_S:
            raise ValueError(f"scene {key[0]} image {key[1]}: rows have different times ({seen[key]} vs {r.time})")
        seen.setdefault(key, r.time)


def average_time_per_image(rows: Iterable) -> float:
    """Mean over images of the per-image time; -1.0 if any row has no time (< 0) or no rows."""
    times: dict[tuple[int, int], float] = {}
    for r in rows:
        if r.time < 0:
            return -1.0
        times.setdefault((r.scene_id, r.im_id), r.time)
    return float(np.mean(list(times.values()))) if times else -1.0


def _atomic_write_text(path: PathLike, text: str) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_bop_csv(path: PathLike, rows: Iterable[PoseRow]) -> None:
    """Write a BOP19 results CSV (header ``scene_id,im_id,obj_id,score,R,t,time``; R 9
    values row-major and t 3 values mm, space separated). Floats are written with full
    precision, so :func:`read_bop_csv` gives the same numbers back. Written atomically."""
    rows = list(rows)
    for r in rows:
        if not isinstance(r, PoseRow):
            raise ValueError(f"rows must be PoseRow, got {type(r).__name__}")
        if not (np.all(np.isfinite(r.R)) and np.all(np.isfinite(r.t)) and math.isfinite(r.score)):
            raise ValueError(f"scene {r.scene_id} im {r.im_id} obj {r.obj_id}: R, t and score must be finite")
    check_consistent_times(rows)
    lines = [",".join(CSV_HEADER)]
    for r in rows:
        lines.append(
            ",".join(
                [
                    str(r.scene_id),
                    str(r.im_id),
                    str(r.obj_id),
                    _fmt(r.score),
                    " ".join(_fmt(v) for v in r.R.reshape(-1)),
                    " ".join(_fmt(v) for v in r.t),
                    _fmt(r.time),
                ]
            )
        )
    _atomic_write_text(path, "\n".join(lines) + "\n")


def read_bop_csv(path: PathLike) -> list[PoseRow]:
    """Read a BOP19 results CSV (the ``time`` column may be missing: -1). Raises
    ``ValueError`` naming the line on malformed rows or inconsistent per-image times."""
    rows: list[PoseRow] = []
    with open(path, encoding="utf-8", newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            return rows
        header = [h.strip() for h in header]
        if header[:6] != CSV_HEADER[:6]:
            raise ValueError(f"{path}: header must start with {','.join(CSV_HEADER[:6])}, got {','.join(header)}")
        has_time = len(header) > 6 and header[6] == "time"
        for line_no, rec in enumerate(reader, start=2):
            if not rec or all(not c.strip() for c in rec):
                continue
            try:
                R = [float(v) for v in rec[4].split()]
                t = [float(v) for v in rec[5].split()]
                if len(R) != 9 or len(t) != 3:
                    raise ValueError(f"R needs 9 values and t 3, got {len(R)} and {len(t)}")
                rows.append(
                    PoseRow(
                        scene_id=int(rec[0]),
                        im_id=int(rec[1]),
                        obj_id=int(rec[2]),
                        score=float(rec[3]),
                        R=np.array(R).reshape(3, 3),
                        t=np.array(t),
                        time=float(rec[6]) if has_time and len(rec) > 6 else -1.0,
                    )
                )
            except (ValueError, IndexError) as exc:
                raise ValueError(f"{path}:{line_no}: malformed row ({exc})") from exc
    check_consistent_times(rows)
    return rows


@dataclass(frozen=True)
class SegmentationRow:
    """One instance mask of a COCO-style BOP segmentation results file.

    bbox: (x, y, w, h) px of the mask; rle: ``{"size": [H, W], "counts": str}``; time:
    seconds for the whole image (-1 = unknown).
    """

    scene_id: int
    im_id: int
    obj_id: int
    score: float
    bbox: tuple[float, float, float, float]
    rle: dict
    time: float = -1.0

    def __post_init__(self) -> None:
        for name in ("scene_id", "im_id", "obj_id"):
            object.__setattr__(self, name, int(getattr(self, name)))
        object.__setattr__(self, "score", float(self.score))
        object.__setattr__(self, "time", float(self.time))
        bbox = tuple(float(v) for v in self.bbox)
        if len(bbox) != 4:
            raise ValueError(f"bbox must have 4 values (x, y, w, h), got {len(bbox)}")
        object.__setattr__(self, "bbox", bbox)
        if not isinstance(self.rle, dict) or "size" not in self.rle or "counts" not in self.rle:
            raise ValueError("rle must be a dict with 'size' and 'counts'")

    @classmethod
    def from_mask(cls, scene_id: int, im_id: int, obj_id: int, score: float, mask: np.ndarray, time: float = -1.0) -> "SegmentationRow":
        """Build from a mask (H, W) bool; the bbox is the tight box of the mask (zeros if empty)."""
        from zeropose.bop.rle import mask_to_rle

        mask = np.asarray(mask).astype(bool)
        if mask.ndim != 2:
            raise ValueError(f"mask must have shape (H, W), got {mask.shape}")
        ys, xs = np.nonzero(mask)
        bbox = (0.0, 0.0, 0.0, 0.0) if len(xs) == 0 else (float(xs.min()), float(ys.min()), float(xs.max() - xs.min() + 1), float(ys.max() - ys.min() + 1))
        return cls(scene_id, im_id, obj_id, score, bbox, mask_to_rle(mask), time)


def write_coco_results(path: PathLike, rows: Iterable[SegmentationRow]) -> None:
    """Write a COCO-style results JSON: list of {scene_id, image_id, category_id, score,
    bbox, segmentation, time}. Written atomically."""
    rows = list(rows)
    check_consistent_times(rows)
    data = [
        {
            "scene_id": r.scene_id,
            "image_id": r.im_id,
            "category_id": r.obj_id,
            "score": r.score,
            "bbox": list(r.bbox),
            "segmentation": {"size": [int(s) for s in r.rle["size"]], "counts": r.rle["counts"]},
            "time": r.time,
        }
        for r in rows
    ]
    _atomic_write_text(path, json.dumps(data))


def read_coco_results(path: PathLike) -> list[SegmentationRow]:
    """Read a COCO-style BOP results JSON (``time`` optional: -1)."""
    with open(path, encoding="utf-8") as f:
        data = json.load(f)
    if not isinstance(data, list):
        raise ValueError(f"{path}: results must be a JSON list, got {type(data).__name__}")
    out = []
    for i, d in enumerate(data):
        try:
            out.append(
                SegmentationRow(
                    scene_id=d["scene_id"],
                    im_id=d["image_id"],
                    obj_id=d["category_id"],
                    score=d["score"],
                    bbox=d.get("bbox", [0, 0, 0, 0]),
                    rle=d["segmentation"],
                    time=d.get("time", -1.0),
                )
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}: entry {i} is malformed ({exc})") from exc
    check_consistent_times(out)
    return out

"""The weight-free default visual backend: handcrafted colour + shape descriptors.

``HandcraftedBackend`` ("handcrafted", version "1") embeds 224 x 224 crops the way DINOv2
ViT-S/14 is used: a 16 x 16 grid of 14 px patches (P = 256, row-major) with one vector
each, plus one image-level vector; every vector has C = 128 float32 values and unit L2
norm (unused trailing values are 0). No weights, no GPU: numpy + OpenCV on the CPU, about
3 ms of CPU time per crop.

* Patch vectors (:mod:`~zeropose.visual.handcrafted_patch`): intensity gradient
  orientation histograms of the patch and its neighbourhoods, silhouette-normal
  histograms around it, hue / relative-brightness histograms, and the patch's position
  in the mask's frame. Views of an object from different directions get different
  patch sets, so S_p ranks templates by viewpoint.
* Image vectors (:mod:`~zeropose.visual.handcrafted_image`): masked hue / brightness
  histogram, radial and angular silhouette mass, outline and texture orientation spectra,
  shape scalars; invariant to in-plane rotation, for object identity.
* In-plane rotation (``canonical_roll``, default on): positions and orientations are
  measured from the mask's major axis (:mod:`~zeropose.visual.handcrafted_frame`), so a
  scene view rolled against the fixed-roll templates still matches its viewpoint.
* Illumination: brightness is divided out per crop (hue, relative value, gradients
  relative to the mean intensity, less a sensor-noise floor); saturation and absolute
  brightness are not used.

Scores (cosines) are mostly positive, the blocks being non-negative histograms: image
level, the best template of the right object typically scores 0.9-0.97 under other
lighting, of another object 0.6-0.8, and background clutter 0.6-0.8. ``embed`` keeps no
mutable state and gives each crop the same bits whatever the batch, so it is
deterministic and safe to call from several threads.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from zeropose.visual.base import VisualEmbeddings
from zeropose.visual.handcrafted_cells import cell_histograms
from zeropose.visual.handcrafted_frame import mask_frame
from zeropose.visual.handcrafted_image import IMAGE_BLOCKS, image_blocks
from zeropose.visual.handcrafted_maps import compute_maps
from zeropose.visual.handcrafted_patch import PATCH_BLOCKS, patch_blocks, position_frequencies

CROP_SIZE = 224
GRID = 16  # patches per side (DINOv2 ViT-S/14 at 224 px)
PATCH_PX = CROP_SIZE // GRID  # 14
EMBED_DIM = 128


def _default_patch_weights() -> dict[str, float]:
    return {
        "grad1": 0.08,
        "grad3": 0.10,
        "grad5": 0.07,
        "edge3": 0.12,
        "edge7": 0.13,
        "colour1": 0.10,
        "colour3": 0.10,
        "position": 0.30,
    }


def _default_image_weights() -> dict[str, float]:
    return {"colour": 0.30, "layout": 0.30, "outline": 0.15, "texture": 0.10, "shape": 0.15}


@dataclass(frozen=True)
class HandcraftedConfig:
    """Settings of :class:`HandcraftedBackend` (defaults are the measured ones).

    * patch_coverage: a patch is valid when at least this fraction of it is on the mask.
    * work_factor: crops are area-averaged by this integer factor first (2: 112 x 112 px,
      7 px cells).
    * max_wb_gain: clip of per-crop grey-world white-balance gains; 1.0 (default) turns it
      off: it cost more (hue shifts of pale colours) than it saved under colour casts.
    * sat_lo / sat_hi / dark_value: saturation ramp from achromatic to chromatic, and the
      value below which hue fades out (it is noise on dark pixels).
    * grad_blur / grad_floor: Gaussian sigma (working px) and sensor-noise floor (intensity
      in [0, 1] per working px) of the intensity gradient.
    * grad_eps / edge_eps: noise floors of the per-cell gradient / silhouette histograms;
      texture_eps: mean relative gradient under which image-level texture fades out;
      spectrum_eps: floor of the image-level Fourier-magnitude blocks.
    * canonical_roll: measure patch positions and orientations in the mask's own frame
      (major axis), so in-plane rotation of the object barely changes the descriptors.
    * position_dirs / position_scales: frequencies of the position code (radians per RMS
      radius).
    * patch_weights / image_weights: share of each block in the squared norm (blocks named
      in ``PATCH_BLOCKS`` / ``IMAGE_BLOCKS``; a weight of 0 drops the block).
    * batch_chunk: crops processed together (bounds memory, about 2 MB per crop).
    * threads: chunks embedded at once in a thread pool (OpenCV and large numpy operations
      release the GIL: two threads embed 124 crops 1.3-1.4x as fast on 2 cores); each chunk
      gives the same bits whatever the thread count, so results do not depend on it.
    """

    patch_coverage: float = 0.3
    work_factor: int = 2
    max_wb_gain: float = 1.0
    sat_lo: float = 0.12
    sat_hi: float = 0.4
    dark_value: float = 0.12
    grad_blur: float = 0.7
    grad_floor: float = 0.01
    grad_eps: float = 0.3
    edge_eps: float = 0.3
    texture_eps: float = 0.02
    spectrum_eps: float = 0.1
    canonical_roll: bool = True
    position_dirs: int = 6
    position_scales: tuple[float, ...] = (1.0, 2.0)
    patch_weights: dict[str, float] = field(default_factory=_default_patch_weights)
    image_weights: dict[str, float] = field(default_factory=_default_image_weights)
    batch_chunk: int = 32
    threads: int = 2

    def __post_init__(self) -> None:
        if not 0.0 < self.patch_coverage <= 1.0:
            raise ValueError(f"patch_coverage must be in (0, 1], got {self.patch_coverage}")
        if self.work_factor not in (1, 2, 7, 14):
            raise ValueError(f"work_factor must divide the 14 px patch (1, 2, 7, 14), got {self.work_factor}")
        if self.max_wb_gain < 1.0:
            raise ValueError(f"max_wb_gain must be >= 1, got {self.max_wb_gain}")
        if not 0.0 <= self.sat_lo < self.sat_hi:
            raise ValueError(f"need 0 <= sat_lo < sat_hi, got {self.sat_lo}, {self.sat_hi}")
        if self.batch_chunk < 1:
            raise ValueError(f"batch_chunk must be >= 1, got {self.batch_chunk}")
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads}")
        for name, ws, allowed in (
            ("patch_weights", self.patch_weights, PATCH_BLOCKS),
            ("image_weights", self.image_weights, IMAGE_BLOCKS),
        ):
            if set(ws) - set(allowed):
                raise ValueError(f"{name} has unknown blocks {sorted(set(ws) - set(allowed))}; known: {allowed}")
            if any(v < 0 for v in ws.values()) or sum(ws.values()) <= 0:
                raise ValueError(f"{name} must be non-negative with a positive sum, got {ws}")


class HandcraftedBackend:
    """Weight-free visual backend (registry name "handcrafted"); see the module doc.

    ``HandcraftedBackend(config=None, **overrides)``: overrides are
    :class:`HandcraftedConfig` fields (e.g. ``patch_coverage=0.5``).
    """

    name = "handcrafted"
    version = "1"
    crop_size = CROP_SIZE
    embed_dim = EMBED_DIM  # C
    grid = GRID  # patches per side
    num_patches = GRID * GRID  # P
    process_safe = True  # pure and small to pickle: the estimator may run it in its worker processes

    def __init__(self, config: HandcraftedConfig | None = None, **overrides) -> None:
        known = {f.name for f in fields(HandcraftedConfig)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise TypeError(f"unknown HandcraftedBackend options {unknown}; known: {sorted(known)}")
        base = config or HandcraftedConfig()
        if overrides:
            base = HandcraftedConfig(**{**{k: getattr(base, k) for k in known}, **overrides})
        self.config = cfg = base
        self._patch_order = [k for k in PATCH_BLOCKS if cfg.patch_weights.get(k, 0.0) > 0]
        self._image_order = [k for k in IMAGE_BLOCKS if cfg.image_weights.get(k, 0.0) > 0]
        work = CROP_SIZE // cfg.work_factor
        cell = PATCH_PX // cfg.work_factor
        rows = np.arange(work) // cell
        self._cell_index = (rows[:, None] * GRID + rows[None, :]).ravel().astype(np.intp)
        self._coords = ((np.arange(work) + 0.5) * cfg.work_factor - 0.5).astype(np.float32)
        c = (np.arange(GRID) + 0.5) * PATCH_PX - 0.5
        yy, xx = np.meshgrid(c, c, indexing="ij")
        self._centres = np.stack([xx.ravel(), yy.ravel()], axis=1).astype(np.float32)
        self._freqs = position_frequencies(cfg.position_dirs, tuple(cfg.position_scales))
        for arr in (self._cell_index, self._coords, self._centres, self._freqs):
            arr.setflags(write=False)
        self._keep_dims: tuple[np.ndarray, np.ndarray] | None = None  # see _non_colour_dims

    # ------------------------------------------------------------------ public
    def embed(self, crops: np.ndarray, masks: np.ndarray) -> VisualEmbeddings:
        """Embed B crops.

        crops: (B, 224, 224, 3) uint8 RGB; masks: (B, 224, 224) bool object masks.
        Returns ``VisualEmbeddings`` with image (B, 128) float32, patches (B, 256, 128)
        float32 (rows unit norm) and patch_valid (B, 256) bool (patch mask coverage >=
        ``patch_coverage``). Raises ``ValueError`` on wrong shapes or dtypes.
        """
        crops, masks = self._check(crops, masks)
        B = crops.shape[0]
        image = np.zeros((B, EMBED_DIM), np.float32)
        patches = np.zeros((B, self.num_patches, EMBED_DIM), np.float32)
        valid = np.zeros((B, self.num_patches), bool)
        step = self.config.batch_chunk
        chunks = [slice(s, s + step) for s in range(0, B, step)]
        workers = min(self.config.threads, len(chunks))
        if workers > 1:
            with ThreadPoolExecutor(workers, thread_name_prefix="handcrafted") as pool:
                done = list(pool.map(lambda sl: self._embed_chunk(crops[sl], masks[sl]), chunks))
        else:
            done = [self._embed_chunk(crops[sl], masks[sl]) for sl in chunks]
        for sl, (im, pa, va) in zip(chunks, done):
            image[sl], patches[sl], valid[sl] = im, pa, va
        return VisualEmbeddings(image=image, patches=patches, patch_valid=valid)

    def colour_free(self, emb: VisualEmbeddings) -> VisualEmbeddings:
        """The same embeddings with the colour blocks (image ``colour``, patch ``colour1`` /
        ``colour3``) zeroed and every vector L2-normalised again (a vector left all zero becomes
        the fixed unit vector, as in ``embed``). Cosines between colour-free vectors compare
        shape, silhouette and texture only: what grey CAD can say about a coloured part."""
        image_keep, patch_keep = self._non_colour_dims()
        return VisualEmbeddings(image=_renormalise(emb.image * image_keep), patches=_renormalise(emb.patches * patch_keep),
                                patch_valid=emb.patch_valid)

    # ----------------------------------------------------------------- private
    def _non_colour_dims(self) -> tuple[np.ndarray, np.ndarray]:
        """(C,) float32 masks, 1 on the dims of the image / patch vectors that are not colour."""
        cached = self._keep_dims
        if cached is None:
            # the block sizes follow from the config alone: embed one blank crop to read them
            crops = np.zeros((1, CROP_SIZE, CROP_SIZE, 3), np.uint8)
            masks = np.ones((1, CROP_SIZE, CROP_SIZE), bool)
            _, pb, ib = self._blocks(crops, masks)
            sizes = {k: int(v.shape[-1]) for blocks in (pb, ib) for k, v in blocks.items()}  # the names differ
            keep = []
            for order, colour in ((self._image_order, ("colour",)), (self._patch_order, ("colour1", "colour3"))):
                m = np.zeros(EMBED_DIM, np.float32)
                at = 0
                for name in order:
                    k = sizes[name]
                    if name not in colour:
                        m[at : at + k] = 1.0
                    at += k
                keep.append(m)
            cached = (keep[0], keep[1])
            for arr in cached:
                arr.setflags(write=False)
            self._keep_dims = cached  # a benign race: every thread computes the same
        return cached

    def _blocks(self, crops: np.ndarray, masks: np.ndarray) -> tuple[Any, dict[str, np.ndarray], dict[str, np.ndarray]]:
        """(working maps, patch blocks, image blocks) of a chunk of crops (see the module doc)."""
        cfg = self.config
        maps = compute_maps(
            crops,
            masks,
            factor=cfg.work_factor,
            max_wb_gain=cfg.max_wb_gain,
            sat_lo=cfg.sat_lo,
            sat_hi=cfg.sat_hi,
            dark_value=cfg.dark_value,
            grad_blur=cfg.grad_blur,
            grad_floor=cfg.grad_floor,
        )
        frame = mask_frame(maps.mask, self._coords, canonical_roll=cfg.canonical_roll)
        cells = cell_histograms(maps, frame, self._cell_index, GRID)
        pb = patch_blocks(cells, frame, self._centres, self._freqs, cfg.grad_eps, cfg.edge_eps)
        ib = image_blocks(cells, maps.mask, self._coords, frame, cfg.texture_eps, cfg.spectrum_eps)
        return maps, pb, ib

    def _check(self, crops: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        crops = np.asarray(crops)
        masks = np.asarray(masks)
        S = CROP_SIZE
        if crops.ndim != 4 or crops.shape[1:] != (S, S, 3):
            raise ValueError(f"crops must have shape (B, {S}, {S}, 3), got {crops.shape}")
        if crops.dtype != np.uint8:
            raise ValueError(f"crops must be uint8, got {crops.dtype} (shape {crops.shape})")
        if masks.shape != crops.shape[:3]:
            raise ValueError(f"masks must have shape {crops.shape[:3]}, got {masks.shape}")
        if masks.dtype != np.bool_:
            raise ValueError(f"masks must be bool, got {masks.dtype} (shape {masks.shape})")
        return np.ascontiguousarray(crops), np.ascontiguousarray(masks)

    def _embed_chunk(self, crops: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cfg = self.config
        maps, pb, ib = self._blocks(crops, masks)
        b = crops.shape[0]
        cell = PATCH_PX // cfg.work_factor
        # exact: the working mask is an area average of the full-resolution one
        cov = maps.mask.reshape(b, GRID, cell, GRID, cell).sum(axis=4).sum(axis=2).reshape(b, -1) / (cell * cell)
        valid = cov >= np.float32(cfg.patch_coverage - 1e-6)
        patches = _assemble([pb[k] for k in self._patch_order], [cfg.patch_weights[k] for k in self._patch_order])
        image = _assemble([ib[k] for k in self._image_order], [cfg.image_weights[k] for k in self._image_order])
        return image, patches, valid


def _renormalise(v: np.ndarray) -> np.ndarray:
    """Rows (..., C) float32 L2-normalised; an all-zero row becomes the fixed unit vector."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    out = np.where(n > 1e-8, v / np.maximum(n, 1e-12), 0.0).astype(np.float32)
    empty = n[..., 0] <= 1e-8
    if np.any(empty):
        out[empty, EMBED_DIM - 1] = 1.0
    return out


def _assemble(blocks: list[np.ndarray], weights: list[float]) -> np.ndarray:
    """Concatenate blocks (..., k_i) scaled by sqrt(weight share), zero-pad to C, L2-normalise."""
    total = float(sum(weights))
    parts = [blk * np.float32(np.sqrt(w / total)) for blk, w in zip(blocks, weights)]
    v = np.concatenate(parts, axis=-1)
    if v.shape[-1] > EMBED_DIM:
        raise ValueError(f"descriptor has {v.shape[-1]} values, more than C={EMBED_DIM}")
    out = np.zeros(v.shape[:-1] + (EMBED_DIM,), np.float32)
    out[..., : v.shape[-1]] = v
    return _renormalise(out)  # an all-zero vector (no mask, no texture) becomes a fixed unit vector, not NaN

"""Per-pixel maps of the handcrafted visual backend: colour, intensity gradients, silhouette.

All maps are computed on a batch of b crops at the working resolution W x W (the crop
area-averaged by an integer factor), with illumination normalised per crop:

* colour: hue (angle in the opponent-colour plane, unchanged by brightness), how chromatic
  a pixel is (HSV saturation ramp, fading on dark pixels), and HSV value relative to the
  object's mean value; optionally after a clipped grey-world white balance over the
  object's pixels (off by default: it shifts the hue of pale colours);
* intensity gradients, less a noise floor, divided by the object's mean intensity
  (invariant to brightness scaling), kept only on the eroded mask so the background
  never counts;
* the gradient of the blurred mask: the silhouette's normal, pointing into the object.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class PixelMaps:
    """Maps of b crops at working resolution W (every array float32 (b, W, W))."""

    mask: np.ndarray  # object coverage in [0, 1]
    grad_mag: np.ndarray  # relative intensity gradient magnitude on the eroded mask
    grad_ori: np.ndarray  # its direction, radians in [0, 2 pi)
    edge_mag: np.ndarray  # silhouette gradient magnitude (blurred mask)
    edge_ori: np.ndarray  # its direction (pointing into the object), radians in [0, 2 pi)
    hue: np.ndarray  # hue angle, degrees in [0, 360)
    chroma_w: np.ndarray  # weight of the pixel's hue in [0, 1] (mask * how chromatic)
    achro_w: np.ndarray  # mask * (1 - chromatic weight)
    value_rel: np.ndarray  # HSV value / its mean over the object


def downsample(x: np.ndarray, factor: int) -> np.ndarray:
    """Area average of (b, S, S) or (b, S, S, 3) by an integer factor -> (b, S/f, S/f[, 3]) float32."""
    if factor == 1:
        return x.astype(np.float32)
    w = x.shape[1] // factor
    out = np.empty((x.shape[0], w, w) + x.shape[3:], np.float32)
    for i in range(x.shape[0]):
        out[i] = cv2.resize(x[i].astype(np.float32), (w, w), interpolation=cv2.INTER_AREA)  # exact block mean
    return out


def _masked_mean(x: np.ndarray, m: np.ndarray, msum: np.ndarray) -> np.ndarray:
    """Mean of (b, W, W, ...) over mask weights (b, W, W) -> (b, ...)."""
    if x.ndim == 4:
        return (x * m[..., None]).sum(axis=(1, 2)) / msum[:, None]
    return (x * m).sum(axis=(1, 2)) / msum


def compute_maps(
    crops: np.ndarray,
    masks: np.ndarray,
    *,
    factor: int,
    max_wb_gain: float,
    sat_lo: float,
    sat_hi: float,
    dark_value: float,
    grad_blur: float,
    grad_floor: float,
) -> PixelMaps:
    """Maps of a batch: crops (b, S, S, 3) uint8 RGB, masks (b, S, S) bool (validated upstream).

    factor: S / W downsampling; max_wb_gain: clip of the grey-world gains (1 disables);
    sat_lo / sat_hi: saturation ramp from achromatic to chromatic; dark_value: values below
    it fade to achromatic (hue is noise on dark pixels); grad_blur: Gaussian sigma (working
    px) before the intensity gradient; grad_floor: gradient magnitude (intensity in [0, 1] per
    working px) subtracted as a sensor-noise floor.
    """
    rgb = downsample(crops, factor)  # (b, W, W, 3), 0..255
    rgb *= np.float32(1.0 / 255.0)
    m = downsample(masks.view(np.uint8), factor)  # (b, W, W) coverage
    b, w = m.shape[:2]
    msum = np.maximum(m.sum(axis=(1, 2)), 1e-3)

    if max_wb_gain > 1.0:  # clipped grey-world white balance on the object's pixels
        mean_c = np.maximum(_masked_mean(rgb, m, msum), 1e-3)  # (b, 3)
        gains = np.clip(mean_c.mean(axis=1, keepdims=True) / mean_c, 1.0 / max_wb_gain, max_wb_gain)
        rgb = rgb * gains[:, None, None, :].astype(np.float32)

    r, g, bl = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    vmax = np.maximum(np.maximum(r, g), bl)
    vmin = np.minimum(np.minimum(r, g), bl)
    sat = (vmax - vmin) / (vmax + np.float32(1e-3))
    o1 = (r - g) * np.float32(np.sqrt(0.5))
    o2 = (r + g - 2.0 * bl) * np.float32(np.sqrt(1.0 / 6.0))
    hue = np.empty_like(o1)
    chroma = np.clip((sat - sat_lo) / (sat_hi - sat_lo), 0.0, 1.0) * np.clip(vmax / dark_value, 0.0, 1.0)
    chroma_w = (chroma * m).astype(np.float32)
    achro_w = ((1.0 - chroma) * m).astype(np.float32)
    vmean = np.maximum(_masked_mean(vmax, m, msum), 1e-3)
    value_rel = vmax / vmean[:, None, None].astype(np.float32)

    # brightness-normalised intensity and its gradient on the eroded mask
    inten = rgb.mean(axis=3)
    imean = np.maximum(_masked_mean(inten, m, msum), 0.02).astype(np.float32)
    inten = np.where(m > 0.5, inten, imean[:, None, None])  # background at the object's mean
    kernel = np.ones((3, 3), np.uint8)
    grad_mag = np.empty_like(m)
    grad_ori = np.empty_like(m)
    edge_mag = np.empty_like(m)
    edge_ori = np.empty_like(m)
    for i in range(b):
        _, hue[i] = cv2.cartToPolar(o2[i], o1[i], angleInDegrees=True)
        im = cv2.GaussianBlur(inten[i], (0, 0), grad_blur) if grad_blur > 0 else inten[i]
        gx = cv2.Sobel(im, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
        gy = cv2.Sobel(im, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
        mag, ang = cv2.cartToPolar(gx, gy)
        interior = cv2.erode((m[i] > 0.5).astype(np.uint8), kernel, iterations=2)
        # soft noise floor on the absolute gradient, then relative to the object's brightness
        grad_mag[i] = np.maximum(mag - grad_floor, 0.0) * (interior / imean[i])
        grad_ori[i] = ang
        mb = cv2.GaussianBlur(m[i], (0, 0), 1.0)
        ex = cv2.Sobel(mb, cv2.CV_32F, 1, 0, ksize=3, scale=0.125)
        ey = cv2.Sobel(mb, cv2.CV_32F, 0, 1, ksize=3, scale=0.125)
        edge_mag[i], edge_ori[i] = cv2.cartToPolar(ex, ey)
    return PixelMaps(
        mask=m,
        grad_mag=grad_mag,
        grad_ori=grad_ori,
        edge_mag=edge_mag,
        edge_ori=edge_ori,
        hue=hue,
        chroma_w=chroma_w,
        achro_w=achro_w,
        value_rel=value_rel.astype(np.float32),
    )

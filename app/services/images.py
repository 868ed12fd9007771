"""Safe decoding of uploaded frames: bounded pixel counts, typed errors naming the part."""

from __future__ import annotations

import io
import warnings

import numpy as np
from PIL import Image, UnidentifiedImageError

from app.problems import ProblemError

_NPY_MAGIC = b"\x93NUMPY"


def configure_pil(max_pixels: int) -> None:
    """Bound PIL's decompression-bomb guard by the settings (it raises above 2x this)."""
    Image.MAX_IMAGE_PIXELS = int(max_pixels)


def _too_large(field: str, w: int, h: int, max_pixels: int) -> ProblemError:
    return ProblemError(413, "image_too_large", f"{field} is {w}x{h} = {w * h} px; the limit is {max_pixels} px",
                        field=field)


def _open(data: bytes, field: str, max_pixels: int, formats: tuple[str, ...]) -> Image.Image:
    if not data:
        raise ProblemError(422, "empty_part", f"{field} is empty", field=field)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            im = Image.open(io.BytesIO(data), formats=formats)
    except (Image.DecompressionBombError, Image.DecompressionBombWarning) as exc:
        raise ProblemError(413, "image_too_large", f"{field}: {exc}", field=field) from None
    except UnidentifiedImageError:
        raise ProblemError(422, "unsupported_image", f"{field} is not a {' or '.join(formats)} image", field=field) from None
    except (OSError, SyntaxError, ValueError) as exc:
        raise ProblemError(422, "invalid_image", f"{field} could not be read: {exc}", field=field) from None
    w, h = im.size
    if w * h > max_pixels:
        raise _too_large(field, w, h, max_pixels)
    try:
        im.load()
    except (OSError, SyntaxError, ValueError, EOFError) as exc:
        msg = str(exc)
        code = "image_truncated" if "truncat" in msg.lower() else "invalid_image"
        raise ProblemError(422, code, f"{field} could not be decoded: {msg}", field=field) from None
    return im


def decode_rgb(data: bytes, max_pixels: int, field: str = "rgb") -> np.ndarray:
    """PNG/JPEG bytes -> (H, W, 3) uint8 RGB."""
    im = _open(data, field, max_pixels, ("PNG", "JPEG"))
    if im.mode != "RGB":
        if im.mode in ("I;16", "I;16B", "I;16L", "I", "F"):
            raise ProblemError(422, "invalid_image", f"{field} must be an 8-bit colour image, got mode {im.mode}",
                               field=field)
        im = im.convert("RGB")
    return np.asarray(im, dtype=np.uint8)


def decode_depth(data: bytes, max_pixels: int, field: str = "depth") -> np.ndarray:
    """16-bit (or 8/32-bit) single-channel PNG, or .npy (2D numeric, no pickles) -> (H, W) array."""
    if data[:6] == _NPY_MAGIC:
        return _decode_npy(data, max_pixels, field)
    im = _open(data, field, max_pixels, ("PNG",))
    if im.mode not in ("I;16", "I;16B", "I;16L", "I", "L", "F"):
        raise ProblemError(422, "invalid_depth", f"{field} must be a single-channel PNG (16-bit), got mode {im.mode}",
                           field=field)
    arr = np.asarray(im)
    if arr.ndim != 2:
        raise ProblemError(422, "invalid_depth", f"{field} must be single-channel, got shape {arr.shape}", field=field)
    return arr


def _decode_npy(data: bytes, max_pixels: int, field: str) -> np.ndarray:
    buf = io.BytesIO(data)
    try:
        version = np.lib.format.read_magic(buf)
        if version == (1, 0):
            shape, _fortran, dtype = np.lib.format.read_array_header_1_0(buf)
        elif version == (2, 0):
            shape, _fortran, dtype = np.lib.format.read_array_header_2_0(buf)
        else:
            raise ValueError(f"unsupported .npy version {version}")
    except ValueError as exc:
        raise ProblemError(422, "invalid_depth", f"{field} is not a valid .npy file: {exc}", field=field) from None
    if dtype.hasobject or not (np.issubdtype(dtype, np.integer) or np.issubdtype(dtype, np.floating)):
        raise ProblemError(422, "invalid_depth", f"{field} must hold numbers, got dtype {dtype}", field=field)
    if len(shape) == 3 and shape[2] == 1:
        shape = shape[:2]
    if len(shape) != 2:
        raise ProblemError(422, "invalid_depth", f"{field} must be a (H, W) array, got shape {tuple(shape)}", field=field)
    h, w = shape
    if w * h > max_pixels:
        raise _too_large(field, w, h, max_pixels)
    try:
        arr = np.load(io.BytesIO(data), allow_pickle=False)
    except (ValueError, EOFError, OSError) as exc:
        raise ProblemError(422, "image_truncated", f"{field} .npy data is incomplete: {exc}", field=field) from None
    return arr.reshape(h, w)


def encode_png(rgb: np.ndarray) -> bytes:
    """(H, W, 3) uint8 -> PNG bytes."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"encode_png needs (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG")
    return buf.getvalue()

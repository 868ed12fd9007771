"""Supported CAD/mesh formats and how a source's format is determined."""

from __future__ import annotations

from pathlib import Path

from zeropose.mesh.errors import UnknownFormatError

# normalised name -> file extensions (without dot) that map to it
FORMATS: dict[str, tuple[str, ...]] = {
    "ply": ("ply",),
    "obj": ("obj",),
    "stl": ("stl",),
    "glb": ("glb",),
    "gltf": ("gltf",),
    "off": ("off",),
    "step": ("step", "stp"),
}
_EXT_TO_FORMAT = {ext: fmt for fmt, exts in FORMATS.items() for ext in exts}


def normalize_file_type(file_type: str) -> str:
    """Map an extension or file name (``".STP"``, ``"stl"``, ``"part.obj"``) to a format name.

    Raises ``UnknownFormatError`` for anything not in ``FORMATS``.
    """
    s = str(file_type).strip().lower()
    if "." in s:
        s = s.rsplit(".", 1)[1]
    fmt = _EXT_TO_FORMAT.get(s)
    if fmt is None:
        known = ", ".join(sorted(_EXT_TO_FORMAT))
        raise UnknownFormatError(f"unsupported mesh file type {file_type!r}; supported: {known}")
    return fmt


def sniff_format(data: bytes) -> str | None:
    """Guess a format from the first bytes of ``data``; None when not recognisable.

    Recognises PLY, glTF binary, glTF JSON, OFF, STEP (ISO 10303-21), STL (ASCII, and binary
    by its size rule) and OBJ.
    """
    head = bytes(data[:512])
    text = head.lstrip().lower()
    if head.startswith(b"glTF"):
        return "glb"
    if text.startswith(b"ply"):
        return "ply"
    if text.startswith(b"iso-10303-21"):
        return "step"
    if text.startswith(b"off") or text.startswith(b"coff") or text.startswith(b"noff"):
        return "off"
    if text.startswith(b"solid") and b"facet" in data[:4096].lower():
        return "stl"
    if len(data) >= 84 and 84 + 50 * int.from_bytes(bytes(data[80:84]), "little") == len(data):
        return "stl"  # binary STL: 80-byte header, uint32 count, 50 bytes per triangle
    if text.startswith(b"{") and b'"asset"' in data[:4096]:
        return "gltf"
    lines = [ln.strip() for ln in text.splitlines()]
    if any(ln.startswith((b"v ", b"vt ", b"vn ", b"mtllib ", b"o ", b"g ")) for ln in lines):
        return "obj"
    return None


def resolve_format(source: str | Path | bytes, file_type: str | None) -> str:
    """The format of ``source``: ``file_type`` if given, else the path's extension, else sniffed.

    Raises ``UnknownFormatError`` when it is unsupported or cannot be determined.
    """
    if file_type is not None:
        return normalize_file_type(file_type)
    if isinstance(source, (bytes, bytearray, memoryview)):
        fmt = sniff_format(bytes(source))
        if fmt is None:
            raise UnknownFormatError(
                "cannot tell the mesh format of raw bytes; pass file_type (e.g. the upload's "
                "file extension: ply, obj, stl, glb, gltf, off, step)"
            )
        return fmt
    suffix = Path(source).suffix
    if not suffix:
        raise UnknownFormatError(f"{str(source)!r} has no file extension; pass file_type")
    return normalize_file_type(suffix)


__all__ = ["FORMATS", "normalize_file_type", "sniff_format", "resolve_format"]

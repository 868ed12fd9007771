"""Hostile inputs: hypothesis strategies for frames (rgb, depth, params) and CAD files, and
hand-made bombs (images, .npy, GLB/glTF, zip, PLY/STL/OFF headers declaring huge counts)."""

from __future__ import annotations

import base64
import functools
import io
import json
import math
import struct
import zipfile
import zlib

import numpy as np
from hypothesis import strategies as st
from PIL import Image

# -- images ---------------------------------------------------------------------------------


def png_chunk(tag: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)


def png_bomb(w: int, h: int, bit_depth: int = 8, colour: int = 0, rows: int = 64) -> bytes:
    """A small PNG declaring w x h pixels of zeros, with the data of its first ``rows`` rows: a
    decompression bomb for any decoder that allocates by the header (or reads on)."""
    channels = {0: 1, 2: 3, 6: 4}[colour]
    row = b"\x00" + b"\x00" * (w * channels * bit_depth // 8)
    comp = zlib.compressobj(9)
    raw = b"".join(comp.compress(row) for _ in range(min(h, rows))) + comp.flush()
    ihdr = struct.pack(">IIBBBBB", w, h, bit_depth, colour, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + png_chunk(b"IHDR", ihdr) + png_chunk(b"IDAT", raw) + png_chunk(b"IEND", b"")


def png_header_only(w: int, h: int) -> bytes:
    """A PNG whose header declares w x h and that has no pixel data at all."""
    return b"\x89PNG\r\n\x1a\n" + png_chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)) + \
        png_chunk(b"IEND", b"")


def encode(arr: np.ndarray, fmt: str = "PNG", mode: str | None = None) -> bytes:
    buf = io.BytesIO()
    im = Image.fromarray(arr, mode=mode) if mode else Image.fromarray(arr)
    im.save(buf, format=fmt)
    return buf.getvalue()


def npy(arr: np.ndarray, allow_pickle: bool = False) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=allow_pickle)
    return buf.getvalue()


def npy_header(shape: tuple, descr: str = "<f4", fortran: bool = False) -> bytes:
    """Only the .npy header (declaring any shape), no data."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": fortran, "shape": shape})
    return buf.getvalue()


SPECIAL_FLOATS = [math.nan, math.inf, -math.inf, 0.0, -0.0, -1.0, 1e-300, 1e300, 1.7976931348623157e308]


@st.composite
def rgb_parts(draw, h: int, w: int) -> bytes:
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    kind = draw(st.sampled_from(["rgb8", "rgb8", "rgba8", "grey8", "grey16", "palette", "jpeg", "bmp", "gif", "tiff",
                                 "truncated", "bad_crc", "random", "empty", "text", "bomb", "header_only", "npy"]))
    img = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    if kind == "rgb8":
        return encode(img)
    if kind == "rgba8":
        return encode(np.concatenate([img, np.full((h, w, 1), 255, np.uint8)], 2))
    if kind == "grey8":
        return encode(img[..., 0])
    if kind == "grey16":
        return encode(rng.integers(0, 65535, (h, w), dtype=np.uint16))
    if kind == "palette":
        return encode(img, "PNG") if h * w < 4 else _palette(img)
    if kind in ("jpeg", "bmp", "gif", "tiff"):
        return encode(img, kind.upper())
    if kind == "truncated":
        data = encode(img)
        return data[: draw(st.integers(0, max(0, len(data) - 1)))]
    if kind == "bad_crc":
        data = bytearray(encode(img))
        data[29] ^= 0xFF  # inside the IHDR CRC
        return bytes(data)
    if kind == "random":
        return draw(st.binary(min_size=1, max_size=2048))
    if kind == "empty":
        return b""
    if kind == "text":
        return draw(st.text(max_size=200)).encode()
    if kind == "bomb":
        return png_bomb(draw(st.sampled_from([20_000, 65_535])), draw(st.sampled_from([20_000, 1])), 8, 0)
    if kind == "header_only":
        return png_header_only(draw(st.sampled_from([1, w, 2**31 - 1])), draw(st.sampled_from([1, h, 2**31 - 1])))
    return npy(img)


def _palette(img: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(img).convert("P").save(buf, format="PNG")
    return buf.getvalue()


@st.composite
def depth_parts(draw, h: int, w: int) -> bytes:
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    kind = draw(st.sampled_from(["png16", "png16", "png16_zero", "png8", "png_rgb", "npy_f32", "npy_f64_special",
                                 "npy_int8", "npy_uint64", "npy_bool", "npy_complex", "npy_pickle", "npy_str",
                                 "npy_hw1", "npy_hw3", "npy_1d", "npy_empty", "npy_bomb", "npy_truncated",
                                 "npy_fortran", "npy_big_endian", "random", "empty", "bomb"]))
    mm = rng.uniform(300, 2000, (h, w))
    if kind == "png16":
        return encode((mm * 10).astype(np.uint16))
    if kind == "png16_zero":
        return encode(np.zeros((h, w), np.uint16))
    if kind == "png8":
        return encode((mm / 10).astype(np.uint8))
    if kind == "png_rgb":
        return encode(rng.integers(0, 256, (h, w, 3), dtype=np.uint8))
    if kind == "npy_f32":
        return npy(mm.astype(np.float32))
    if kind == "npy_f64_special":
        d = mm.copy()
        flat = d.reshape(-1)
        idx = rng.integers(0, flat.size, max(1, flat.size // 3))
        flat[idx] = rng.choice(SPECIAL_FLOATS, idx.size)
        return npy(d)
    if kind == "npy_int8":
        return npy(rng.integers(-128, 127, (h, w), dtype=np.int8))
    if kind == "npy_uint64":
        return npy(rng.integers(0, 2**63, (h, w), dtype=np.uint64))
    if kind == "npy_bool":
        return npy(rng.integers(0, 2, (h, w)).astype(bool))
    if kind == "npy_complex":
        return npy(mm.astype(np.complex64))
    if kind == "npy_pickle":
        return npy(np.array([{"a": 1}] * 3, dtype=object), allow_pickle=True)
    if kind == "npy_str":
        return npy(np.full((h, w), "x"))
    if kind == "npy_hw1":
        return npy(mm[..., None].astype(np.float32))
    if kind == "npy_hw3":
        return npy(np.repeat(mm[..., None], 3, 2).astype(np.float32))
    if kind == "npy_1d":
        return npy(mm.reshape(-1).astype(np.float32))
    if kind == "npy_empty":
        return npy(np.zeros((0, w), np.float32))
    if kind == "npy_bomb":
        return npy_header(draw(st.sampled_from([(100_000, 100_000), (2**31, 2**31), (h, w * 10**9)])))
    if kind == "npy_truncated":
        data = npy(mm.astype(np.float32))
        return data[: draw(st.integers(0, len(data) - 1))]
    if kind == "npy_fortran":
        return npy(np.asfortranarray(mm.astype(np.float32)))
    if kind == "npy_big_endian":
        return npy(mm.astype(">f8"))
    if kind == "random":
        return draw(st.binary(min_size=1, max_size=2048))
    if kind == "empty":
        return b""
    return png_bomb(20_000, 20_000, 16, 0)


def _plausible_K(h: int, w: int) -> list[float]:
    f = float(max(w, h))
    return [f, 0.0, w / 2, 0.0, f, h / 2, 0.0, 0.0, 1.0]


@st.composite
def k_values(draw, h: int, w: int):
    K = _plausible_K(h, w)
    kind = draw(st.sampled_from(["ok", "ok", "special", "zero_focal", "negative_focal", "nested", "wrong_len",
                                 "ragged", "strings", "null", "dict", "huge_list"]))
    if kind == "special":
        for i in draw(st.lists(st.integers(0, 8), min_size=1, max_size=4)):
            K[i] = draw(st.sampled_from(SPECIAL_FLOATS))
        return K
    if kind == "zero_focal":
        K[0] = K[4] = 0.0
        return K
    if kind == "negative_focal":
        K[0], K[4] = -K[0], -K[4]
        return K
    if kind == "nested":
        return [K[0:3], K[3:6], K[6:9]]
    if kind == "wrong_len":
        return K[: draw(st.integers(0, 8))]
    if kind == "ragged":
        return [K[0:3], K[3:5], K[5:9]]
    if kind == "strings":
        return [str(v) for v in K[:8]] + ["nope"]
    if kind == "null":
        return None
    if kind == "dict":
        return {"fx": K[0]}
    if kind == "huge_list":
        return [1.0] * 100_000
    return K


@st.composite
def params_part(draw, h: int, w: int, object_ids: list[str]):
    if draw(st.integers(0, 9)) < 5:  # half the time clean params, so the images get decoded and run
        return json.dumps({"K": _plausible_K(h, w), "depth_scale": draw(st.sampled_from([0.1, 1.0])),
                           "object_ids": draw(st.sampled_from([object_ids, None])),
                           "options": {"max_instances": draw(st.integers(1, 3))}})
    params = {"K": draw(k_values(h, w)),
              "depth_scale": draw(st.one_of(st.sampled_from([0.1, 1.0, 0.1, 10.0]), st.sampled_from(SPECIAL_FLOATS),
                                            st.sampled_from(["0.1", None, True, [0.1]])))}
    ids = draw(st.sampled_from(["ready", "none", "unknown", "junk", "empty", "many"]))
    if ids == "ready":
        params["object_ids"] = object_ids
    elif ids == "unknown":
        params["object_ids"] = ["obj_" + "0" * 32]
    elif ids == "junk":
        params["object_ids"] = [draw(st.text(max_size=80)), 5, None]
    elif ids == "empty":
        params["object_ids"] = []
    elif ids == "many":
        params["object_ids"] = [f"obj_{i}" for i in range(5000)]
    if draw(st.booleans()):
        params["options"] = draw(st.dictionaries(st.sampled_from(["top_k", "score_threshold", "max_instances", "x"]),
                                                 st.one_of(st.integers(-5, 10**9), st.floats(allow_nan=True),
                                                           st.none(), st.text(max_size=5)), max_size=3))
    how = draw(st.sampled_from(["json", "json", "json", "not_json", "not_object", "empty", "huge"]))
    if how == "not_json":
        return "{K: [1, 2"
    if how == "not_object":
        return json.dumps([1, 2, 3])
    if how == "empty":
        return ""
    if how == "huge":
        return json.dumps({**params, "pad": "x" * 500_000})
    return json.dumps(params)  # NaN / Infinity are written as such: Python's json accepts them


@st.composite
def frames(draw, object_ids: list[str]):
    """(rgb bytes, depth bytes, params text, depth file name)."""
    h, w = draw(st.sampled_from([(48, 64), (48, 64), (1, 1), (2, 3), (60, 80), (120, 160)]))
    dh, dw = draw(st.sampled_from([(h, w), (h, w), (h, w), (w, h), (h + 1, w)]))
    depth = draw(depth_parts(dh, dw))
    name = "d.npy" if depth[:6] == b"\x93NUMPY" else "d.png"
    return draw(rgb_parts(h, w)), depth, draw(params_part(h, w, object_ids)), name


# -- meshes ---------------------------------------------------------------------------------


def ply_ascii(vertices, faces, declared_v: int | None = None, declared_f: int | None = None) -> bytes:
    nv = len(vertices) if declared_v is None else declared_v
    nf = len(faces) if declared_f is None else declared_f
    head = (f"ply\nformat ascii 1.0\nelement vertex {nv}\nproperty float x\nproperty float y\nproperty float z\n"
            f"element face {nf}\nproperty list uchar int vertex_indices\nend_header\n")
    body = "".join(" ".join(repr(float(c)) for c in v) + "\n" for v in vertices)
    body += "".join(f"{len(f)} " + " ".join(str(int(i)) for i in f) + "\n" for f in faces)
    return (head + body).encode()


def ply_binary_header_only(nv: int, nf: int) -> bytes:
    return (f"ply\nformat binary_little_endian 1.0\nelement vertex {nv}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face {nf}\nproperty list uchar int vertex_indices\nend_header\n").encode() \
        + b"\x00" * 64


def stl_binary_huge_count(count: int = 2**32 - 1) -> bytes:
    return b"\x00" * 80 + struct.pack("<I", count) + b"\x00" * 50 * 3


def off_huge(nv: int = 10**12) -> bytes:
    return f"OFF\n{nv} {nv} 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n".encode()


def _glb(doc: dict, bin_chunk: bytes, declared_bin_len: int | None = None, declared_total: int | None = None) -> bytes:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    bin_chunk += b"\x00" * (-len(bin_chunk) % 4)
    bin_len = len(bin_chunk) if declared_bin_len is None else declared_bin_len
    body = struct.pack("<I4s", len(js), b"JSON") + js + struct.pack("<I4s", bin_len, b"BIN\x00") + bin_chunk
    total = 12 + len(body) if declared_total is None else declared_total
    return struct.pack("<4sII", b"glTF", 2, total) + body


_TETRA_V = np.array([[0, 0, 0], [50, 0, 0], [0, 50, 0], [0, 0, 50]], np.float32)
_TETRA_F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], np.uint32)


def _tri_doc(count: int, byte_length: int, uri: str | None = None, images: list | None = None) -> dict:
    """A glTF document for one tetrahedron (``count`` overrides both accessor counts)."""
    buf = {"byteLength": byte_length}
    if uri is not None:
        buf["uri"] = uri
    nv = _TETRA_V.nbytes
    doc = {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "buffers": [buf],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": nv},
                        {"buffer": 0, "byteOffset": nv, "byteLength": _TETRA_F.nbytes}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": count or 4, "type": "VEC3",
                       "min": [0, 0, 0], "max": [50, 50, 50]},
                      {"bufferView": 1, "componentType": 5125, "count": count or 12, "type": "SCALAR"}],
    }
    if images is not None:
        doc["images"] = images
        doc["textures"] = [{"source": 0}]
        doc["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
        doc["meshes"][0]["primitives"][0]["material"] = 0
        doc["meshes"][0]["primitives"][0]["attributes"]["TEXCOORD_0"] = 2
    return doc


def _tri_bin() -> bytes:
    return _TETRA_V.tobytes() + _TETRA_F.tobytes()


def glb_bombs() -> dict[str, bytes]:
    """GLB/glTF files that declare far more than they hold, or carry a decompression bomb."""
    tri = _tri_bin()
    uv = np.array([[0, 0], [1, 0], [0, 1], [1, 1]], np.float32).tobytes()
    bomb = png_bomb(30_000, 30_000, 8, 2)  # declares 2.7 GB of RGB
    with_img = _tri_doc(0, len(tri) + len(uv) + len(bomb), images=[{"bufferView": 3, "mimeType": "image/png"}])
    with_img["bufferViews"] += [{"buffer": 0, "byteOffset": len(tri), "byteLength": len(uv)},
                                {"buffer": 0, "byteOffset": len(tri) + len(uv), "byteLength": len(bomb)}]
    with_img["accessors"].append({"bufferView": 2, "componentType": 5126, "count": 4, "type": "VEC2"})
    return {
        "valid_tetra.glb": _glb(_tri_doc(0, len(tri)), tri),
        "huge_buffer_bytelength.glb": _glb(_tri_doc(0, 2**40), tri),
        "huge_accessor_count.glb": _glb(_tri_doc(2**31 - 1, len(tri)), tri),
        "huge_bin_chunk_length.glb": _glb(_tri_doc(0, len(tri)), tri, declared_bin_len=2**32 - 4),
        "huge_total_length.glb": _glb(_tri_doc(0, len(tri)), tri, declared_total=2**32 - 1),
        "png_bomb_texture.glb": _glb(with_img, tri + uv + bomb),
        "data_uri_short.gltf": json.dumps(_tri_doc(0, 2**40, uri="data:application/octet-stream;base64,"
                                                   + base64.b64encode(tri).decode())).encode(),
        "external_uri.gltf": json.dumps(_tri_doc(0, len(tri), uri="../../../../etc/passwd")).encode(),
        "truncated.glb": _glb(_tri_doc(0, len(tri)), tri)[:40],
    }


@functools.lru_cache(maxsize=4)
def zip_bomb(inner_name: str = "model.obj", size: int = 2**28) -> bytes:
    """A zip holding one file of ``size`` zero bytes (256 MiB in ~260 kB by default)."""
    buf = io.BytesIO()
    info = zipfile.ZipInfo(inner_name)
    info.compress_type = zipfile.ZIP_DEFLATED
    with zipfile.ZipFile(buf, "w") as z:
        with z.open(info, "w", force_zip64=True) as f:
            chunk = b"\0" * (1 << 24)
            for _ in range(size // len(chunk)):
                f.write(chunk)
    return buf.getvalue()


def nasty_meshes() -> dict[str, bytes]:
    """Named hostile CAD files (file name -> bytes); the extension says the claimed format."""
    rng = np.random.default_rng(0)
    box = np.array([[0, 0, 0], [50, 0, 0], [0, 50, 0], [0, 0, 50]], float)
    out = {
        "empty.ply": b"",
        "no_faces.ply": ply_ascii(box, []),
        "no_vertices.ply": ply_ascii([], [[0, 1, 2]]),
        "nan_vertices.ply": ply_ascii([[math.nan, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], [[0, 1, 2], [0, 2, 3]]),
        "inf_vertices.ply": ply_ascii([[math.inf, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], [[0, 1, 2], [0, 2, 3]]),
        "out_of_range_faces.ply": ply_ascii(box, [[0, 1, 99], [0, -5, 2]]),
        "coincident.ply": ply_ascii([[1, 1, 1]] * 4, [[0, 1, 2], [1, 2, 3]]),
        "flat.ply": ply_ascii([[0, 0, 0], [50, 0, 0], [0, 50, 0], [50, 50, 0]], [[0, 1, 2], [1, 2, 3]]),
        "huge_coords.ply": ply_ascii(box * 1e30, [[0, 1, 2], [0, 2, 3], [0, 1, 3], [1, 2, 3]]),
        "tiny_coords.ply": ply_ascii(box * 1e-30, [[0, 1, 2], [0, 2, 3], [0, 1, 3], [1, 2, 3]]),
        "declares_1e12_vertices.ply": ply_ascii(box, [[0, 1, 2]], declared_v=10**12),
        "declares_1e12_faces.ply": ply_ascii(box, [[0, 1, 2]], declared_f=10**12),
        "binary_declares_1e9.ply": ply_binary_header_only(10**9, 10**9),
        "non_triangles.ply": ply_ascii(box, [[0], [0, 1], [0, 1, 2, 3, 0, 1, 2]]),
        "triangle_soup.ply": ply_ascii(rng.uniform(0, 80, (300, 3)), rng.integers(0, 300, (400, 3))),
        "duplicate_faces.ply": ply_ascii(box, [[0, 1, 2]] * 50 + [[0, 2, 3], [0, 1, 3], [1, 2, 3]]),
        "stl_huge_count.stl": stl_binary_huge_count(),
        "off_huge.off": off_huge(),
        "obj_junk_indices.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 999999999\nf -7 0 1\nf a b c\n",
        "obj_nan.obj": b"v nan 0 0\nv inf 1 0\nv 0 1 0\nf 1 2 3\n",
        "obj_only_comments.obj": b"# nothing\n" * 1000,
        "random.ply": rng.integers(0, 256, 4096, dtype=np.uint8).tobytes(),
        "text_as_glb.glb": b"hello, I am not a GLB",
        "zip_bomb.glb": zip_bomb("model.obj"),
        "zip_bomb.obj": zip_bomb("model.obj"),
        "zip_bomb.zip": zip_bomb("model.obj"),
        "step_junk.step": b"ISO-10303-21;\nHEADER;\nENDSEC;\nDATA;\n#1=JUNK('x',(#2));\nENDSEC;\nEND-ISO-10303-21;\n",
        "step_truncated.stp": b"ISO-10303-21;\nHEADER;\nFILE_DESCRIPTION((''),'2;1');\n",
        "no_extension": b"ply\nformat ascii 1.0\n",
    }
    out.update(glb_bombs())
    return out


@st.composite
def random_plys(draw) -> bytes:
    """ASCII PLY with hostile numbers: NaN/inf/huge coordinates, junk indices, wrong declared counts."""
    nv = draw(st.integers(0, 40))
    hostile = draw(st.booleans())  # else finite coordinates and in-range triangles (often accepted)
    coords = st.one_of(st.floats(-1e3, 1e3), st.sampled_from(SPECIAL_FLOATS)) if hostile else st.floats(-100, 100)
    vertices = draw(st.lists(st.tuples(coords, coords, coords), min_size=nv, max_size=nv))
    if hostile:
        faces = draw(st.lists(st.lists(st.integers(-3, nv + 3), min_size=0, max_size=5), max_size=60))
        declared_v = draw(st.one_of(st.none(), st.integers(0, 10**6), st.just(2**63)))
        declared_f = draw(st.one_of(st.none(), st.integers(0, 10**6)))
    else:
        idx = st.integers(0, max(0, nv - 1))
        faces = draw(st.lists(st.lists(idx, min_size=3, max_size=3), max_size=60)) if nv else []
        declared_v = declared_f = None
    return ply_ascii(vertices, faces, declared_v, declared_f)

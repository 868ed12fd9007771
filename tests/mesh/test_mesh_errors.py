"""Every bad-mesh case raises its typed ``MeshError`` with a stable code and a useful message."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from zeropose.mesh import (
    AbsurdSizeError,
    DegenerateMeshError,
    EmptyMeshError,
    MeshError,
    NonFiniteVerticesError,
    TooManyFacesError,
    UnknownFormatError,
    UnreadableMeshError,
    load_mesh,
)


def _ply(vertices, faces) -> bytes:
    lines = [
        "ply",
        "format ascii 1.0",
        f"element vertex {len(vertices)}",
        "property float x",
        "property float y",
        "property float z",
        f"element face {len(faces)}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    lines += [" ".join(str(c) for c in v) for v in vertices]
    lines += ["3 " + " ".join(str(i) for i in f) for f in faces]
    return ("\n".join(lines) + "\n").encode()


TETRA_V = [[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]]
TETRA_F = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]


@pytest.mark.parametrize(
    "cls, code",
    [
        (UnreadableMeshError, "unreadable"),
        (UnknownFormatError, "unknown_format"),
        (EmptyMeshError, "empty"),
        (NonFiniteVerticesError, "non_finite"),
        (DegenerateMeshError, "degenerate"),
        (AbsurdSizeError, "absurd_size"),
        (TooManyFacesError, "too_many_faces"),
    ],
)
def test_error_classes(cls, code):
    err = cls("msg")
    assert isinstance(err, MeshError) and isinstance(err, ValueError)
    assert err.code == code
    assert err.to_dict() == {"code": code, "message": "msg"}


def test_valid_tetrahedron_loads():
    assert load_mesh(_ply(TETRA_V, TETRA_F), "mm", file_type="ply").num_faces == 4


def test_missing_file(tmp_path):
    with pytest.raises(UnreadableMeshError, match="not found") as e:
        load_mesh(tmp_path / "nope.ply")
    assert e.value.code == "unreadable"


@pytest.mark.parametrize("ext", ["ply", "glb", "off", "step"])
def test_garbage_is_unreadable(ext):
    with pytest.raises(UnreadableMeshError):
        load_mesh(b"this is not a mesh file at all", file_type=ext)


def test_truncated_binary_ply_is_unreadable():
    data = trimesh.creation.box((10, 10, 10)).export(file_type="ply")
    with pytest.raises(UnreadableMeshError):
        load_mesh(data[: len(data) // 2], file_type="ply")


def test_empty_inputs(tmp_path):
    with pytest.raises(EmptyMeshError):
        load_mesh(b"", file_type="ply")
    (tmp_path / "empty.obj").write_bytes(b"")
    with pytest.raises(EmptyMeshError):
        load_mesh(tmp_path / "empty.obj")
    with pytest.raises(EmptyMeshError):  # vertices but no faces: a point cloud
        load_mesh(b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", file_type="obj")
    with pytest.raises(EmptyMeshError):
        load_mesh(_ply(TETRA_V, []), file_type="ply")


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_non_finite_vertices(bad):
    v = [list(map(str, p)) for p in TETRA_V]
    v[2][1] = bad
    with pytest.raises(NonFiniteVerticesError, match="1 of 4 vertices") as e:
        load_mesh(_ply(v, TETRA_F), "mm", file_type="ply")
    assert e.value.code == "non_finite"


def test_coincident_vertices_are_degenerate():
    with pytest.raises(DegenerateMeshError, match="coincide"):
        load_mesh(_ply([[1, 2, 3]] * 4, TETRA_F), "mm", file_type="ply")


def test_planar_mesh_is_degenerate():
    with pytest.raises(DegenerateMeshError, match="flat"):
        load_mesh(_ply([[0, 0, 0], [10, 0, 0], [0, 10, 0], [10, 10, 0]], [[0, 1, 2], [1, 3, 2]]), "mm", file_type="ply")


def test_tilted_planar_mesh_is_degenerate():
    """A plane not aligned with any axis has non-zero bbox extents but is still flat."""
    plane = trimesh.creation.box((40.0, 30.0, 1.0))
    plane.vertices[:, 2] = 0.0
    R = trimesh.transformations.rotation_matrix(0.7, [1.0, 2.0, 0.5])
    plane.apply_transform(R)
    assert np.all(np.ptp(plane.vertices, axis=0) > 1.0)
    with pytest.raises(DegenerateMeshError, match="flat"):
        load_mesh(plane.export(file_type="ply"), "mm", file_type="ply")


def test_thin_plate_is_not_degenerate():
    plate = trimesh.creation.box((100.0, 80.0, 0.5))
    assert load_mesh(plate.export(file_type="ply"), "mm", file_type="ply").info.size[2] == pytest.approx(0.5)


def test_all_zero_area_faces_are_degenerate():
    with pytest.raises(DegenerateMeshError, match="zero area"):
        load_mesh(_ply(TETRA_V, [[0, 0, 1], [2, 2, 3], [1, 3, 3]]), "mm", file_type="ply")


def test_out_of_range_face_index_is_unreadable():
    with pytest.raises(UnreadableMeshError):
        load_mesh(_ply(TETRA_V, [[0, 1, 7]]), "mm", file_type="ply")


def test_absurdly_small_suggests_metres():
    # a 50 mm part exported in metres but declared as mm
    data = trimesh.creation.box((0.05, 0.03, 0.02)).export(file_type="ply")
    with pytest.raises(AbsurdSizeError) as e:
        load_mesh(data, "mm", file_type="ply")
    assert e.value.code == "absurd_size"
    assert "units='m'" in str(e.value)


def test_absurdly_large_suggests_a_smaller_unit():
    # a 200 mm part declared as metres -> 200 m
    data = trimesh.creation.box((200.0, 100.0, 50.0)).export(file_type="ply")
    with pytest.raises(AbsurdSizeError) as e:
        load_mesh(data, "m", file_type="ply")
    assert "units='mm'" in str(e.value)


def test_absurd_in_every_unit_says_so():
    data = trimesh.creation.box((1e-6, 1e-6, 1e-6)).export(file_type="ply")
    with pytest.raises(AbsurdSizeError, match="No supported unit"):
        load_mesh(data, file_type="ply")


def test_too_many_faces_says_to_decimate():
    data = trimesh.creation.box((10, 10, 10)).export(file_type="ply")
    with pytest.raises(TooManyFacesError, match="decimate=True") as e:
        load_mesh(data, "mm", file_type="ply", max_faces=10)
    assert e.value.code == "too_many_faces"
    assert load_mesh(data, "mm", file_type="ply", max_faces=12).num_faces == 12


@pytest.mark.parametrize(
    "kwargs",
    [
        {"max_faces": 0},
        {"max_faces": 1.5},
        {"target_faces": 100},  # without decimate
        {"decimate": True, "target_faces": 2},
        {"decimate": True, "max_faces": 100, "target_faces": 200},
    ],
)
def test_bad_arguments_are_value_errors(kwargs):
    data = trimesh.creation.box((10, 10, 10)).export(file_type="ply")
    with pytest.raises(ValueError) as e:
        load_mesh(data, "mm", file_type="ply", **kwargs)
    assert not isinstance(e.value, MeshError)

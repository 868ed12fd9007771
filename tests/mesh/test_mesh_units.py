"""Unit handling: declared units scale exactly, ``auto`` picks mm vs m with a reason."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from zeropose.mesh import UNIT_TO_MM, infer_units, load_mesh
from zeropose.mesh.units import AUTO_METRES_BELOW, decide_units


def _cube_obj(side: float, center=(0.0, 0.0, 0.0)) -> bytes:
    cube = trimesh.creation.box((side, side, side))
    cube.apply_translation(center)
    return cube.export(file_type="obj").encode()


def test_metre_and_millimetre_cubes_are_identical():
    in_m = load_mesh(_cube_obj(0.1, (0.2, 0.0, -0.05)), "m", file_type="obj")
    in_mm = load_mesh(_cube_obj(100.0, (200.0, 0.0, -50.0)), "mm", file_type="obj")
    # 0.05 m and 0.2 m parse to doubles whose product with 1000 rounds to 50 and 200 exactly
    np.testing.assert_array_equal(in_m.vertices, in_mm.vertices)
    assert in_m.info == in_mm.info
    assert in_m.content_hash == in_mm.content_hash
    assert in_m.scale_to_mm == 1000.0 and in_mm.scale_to_mm == 1.0
    assert not in_m.units_inferred and not in_mm.units_inferred


@pytest.mark.parametrize("unit", ["cm", "in", "m", "mm"])
def test_declared_units_scale_by_their_factor(unit):
    side = 4.0
    model = load_mesh(_cube_obj(side), unit, file_type="obj")
    assert model.units == unit
    np.testing.assert_allclose(model.info.size, side * UNIT_TO_MM[unit], rtol=1e-12)
    assert model.info.diameter == pytest.approx(np.sqrt(3) * side * UNIT_TO_MM[unit], rel=1e-12)
    assert unit in model.units_reason


def test_inch_is_25_4_mm():
    model = load_mesh(_cube_obj(2.0), "in", file_type="obj")
    np.testing.assert_allclose(model.info.size, 50.8, rtol=1e-12)


def test_auto_infers_metres_for_small_extents():
    model = load_mesh(_cube_obj(0.1), file_type="obj")
    assert model.units == "m" and model.units_inferred
    assert "metres" in model.units_reason and "0.1" in model.units_reason
    np.testing.assert_allclose(model.info.size, 100.0, rtol=1e-12)


def test_auto_infers_millimetres_for_large_extents():
    model = load_mesh(_cube_obj(100.0), file_type="obj")
    assert model.units == "mm" and model.units_inferred
    assert "millimetres" in model.units_reason and "100" in model.units_reason
    np.testing.assert_allclose(model.info.size, 100.0, rtol=1e-12)


def test_auto_flags_ambiguous_extents():
    assert "close to the mm/m threshold" in infer_units(AUTO_METRES_BELOW * 1.2).reason
    assert "close to" not in infer_units(200.0).reason


@settings(max_examples=200, deadline=None)
@given(size_mm=st.floats(min_value=5.0, max_value=3000.0))
def test_auto_is_right_for_supported_part_sizes_in_either_unit(size_mm):
    """A part of 5 mm .. 3 m is read correctly whether the file is in mm or in m."""
    assert infer_units(size_mm).unit == "mm"
    assert infer_units(size_mm / 1000.0).unit == "m"


def test_step_is_always_metres():
    d = decide_units("auto", 0.05, "step")
    assert (d.unit, d.inferred) == ("m", False)
    assert decide_units("cm", 0.05, "step").unit == "m"


@pytest.mark.parametrize("bad", ["km", "", "MM2", None, 3])
def test_invalid_units_argument(bad):
    with pytest.raises(ValueError, match="units must be one of"):
        load_mesh(_cube_obj(1.0), bad, file_type="obj")


def test_units_argument_is_case_insensitive():
    assert load_mesh(_cube_obj(10.0), "MM", file_type="obj").units == "mm"

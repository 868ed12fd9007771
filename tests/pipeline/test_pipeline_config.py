"""PipelineConfig: typed defaults, checked values, per-call overrides."""

import pytest

from zeropose.pipeline import PipelineConfig


@pytest.mark.parametrize("field, value, message", [
    ("top_k", 0, "top_k must be >= 1, got 0"),
    ("max_instances", 0, "max_instances must be >= 1, got 0"),
    ("id_alternatives", -1, "id_alternatives must be >= 0, got -1"),
    ("id_margin", -0.1, "id_margin must be >= 0, got -0.1"),
    ("id_margin", float("nan"), "id_margin must be >= 0, got nan"),
    ("residual_weight", -1.0, "residual_weight must be >= 0, got -1.0"),
    ("verify_icp", "plane", "verify_icp must be 'both', 'point_to_plane' or 'point_to_point', got 'plane'"),
    ("grey_cad_colour", "grey", "grey_cad_colour must be 'ignore' or 'match'"),
    ("min_quality", 1.5, r"min_quality must be in \[0, 1\], got 1.5"),
    ("release_coverage", -0.1, r"release_coverage must be in \[0, 1\], got -0.1"),
    ("retry_fit", 1.2, r"retry_fit must be in \[0, 1\], got 1.2"),
    ("retry_min_fit", -0.5, r"retry_min_fit must be in \[0, 1\], got -0.5"),
    ("retry_outline", 2.0, r"retry_outline must be in \[0, 1\], got 2.0"),
    ("retry_templates", -1, "retry_templates must be >= 0, got -1"),
])
def test_bad_values_name_the_field(field, value, message):
    with pytest.raises(ValueError, match=message):
        PipelineConfig(**{field: value})
    with pytest.raises(ValueError, match=message):
        PipelineConfig().with_overrides(**{field: value})


def test_overrides_copy_and_unknown_names_are_refused():
    base = PipelineConfig()
    fast = base.with_overrides(id_alternatives=0)
    assert fast.id_alternatives == 0 and base.id_alternatives == 1 and fast.gate_width is True
    with pytest.raises(ValueError, match=r"unknown pipeline option\(s\) \['id_alternative'\]"):
        base.with_overrides(id_alternative=0)


def test_the_depth_tolerance_is_the_fixed_one_or_the_diameter_fraction_when_larger():
    cfg = PipelineConfig()
    assert cfg.depth_tolerance_mm(100.0) == cfg.depth_fit_tol_mm == 10.0  # 5% of 100 mm is 5 mm
    assert cfg.depth_tolerance_mm(400.0) == 20.0
    assert PipelineConfig(depth_fit_tol_frac=0.0).depth_tolerance_mm(400.0) == 10.0

"""Typed settings of the synthetic BOP scene generator (frozen dataclasses with defaults).

Ranges are ``(low, high)`` tuples sampled uniformly (integers inclusive). Lengths in mm,
angles in degrees, image values in 0..255 units unless stated.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

MODES = ("bin", "tabletop")


def _check_range(name: str, r: tuple, low: float | None = None, high: float | None = None) -> None:
    if len(r) != 2 or r[0] > r[1]:
        raise ValueError(f"{name} must be a (low, high) pair with low <= high, got {r!r}")
    if low is not None and r[0] < low:
        raise ValueError(f"{name} must be >= {low}, got {r!r}")
    if high is not None and r[1] > high:
        raise ValueError(f"{name} must be <= {high}, got {r!r}")


@dataclass(frozen=True)
class CameraConfig:
    """Kinect/RealSense-like camera: intrinsics jitter and viewpoints about the scene centre.

    focal_px: fx drawn from this range; fy = fx * (1 + N(0, focal_aspect_jitter)).
    principal_jitter_px: cx, cy = image centre + U(-j, j).
    elevation_deg: camera elevation above the support plane (90 = straight down).
    distance_mm: camera-to-target distance range; the distance that fits the scene in the
      view is drawn within it (``fit_margin`` x the scene radius fills the shorter half-FOV).
    roll_deg: in-plane roll drawn from U(-roll, roll).
    target_jitter_mm: look-at point = scene centre + U(-j, j) per axis (z halved).
    """

    width: int = 640
    height: int = 480
    focal_px: tuple[float, float] = (570.0, 620.0)
    focal_aspect_jitter: float = 0.003
    principal_jitter_px: float = 4.0
    elevation_deg: tuple[float, float] = (30.0, 90.0)
    distance_mm: tuple[float, float] = (500.0, 1200.0)
    fit_margin: float = 1.1
    roll_deg: float = 180.0
    target_jitter_mm: float = 30.0

    def __post_init__(self) -> None:
        if self.width < 16 or self.height < 16:
            raise ValueError(f"image size must be >= 16x16, got {self.width}x{self.height}")
        _check_range("focal_px", self.focal_px, low=1.0)
        _check_range("elevation_deg", self.elevation_deg, low=1.0, high=90.0)
        _check_range("distance_mm", self.distance_mm, low=50.0)


@dataclass(frozen=True)
class SceneConfig:
    """What goes into a scene and how densely it is packed.

    mode: "bin" (objects dropped into a box-shaped bin, random orientations, stacked) or
      "tabletop" (objects in stable resting poses on a table, no overlaps).
    instances_per_object: instances of each object per scene (same object repeated).
    objects_per_scene: how many distinct objects (None = all given objects).
    distractors: number of random primitives (boxes, cylinders, spheres, cones).
    distractor_size_mm: size range of a distractor's largest extent.
    density: fraction of the floor the objects' footprints cover; it sets the floor area
      (small = sparse, no occlusion; >= 1 = piled, heavy occlusion in bin mode).
    random_pose_prob: tabletop only: probability of a random (not resting) orientation put
      with its lowest point on the table.
    bin_wall_height_mm: None = 0.6 x the largest object diameter (clamped to 60..250 mm).
    """

    mode: str = "bin"
    instances_per_object: tuple[int, int] = (1, 3)
    objects_per_scene: int | None = None
    distractors: tuple[int, int] = (1, 4)
    distractor_size_mm: tuple[float, float] = (30.0, 120.0)
    density: float = 0.5
    random_pose_prob: float = 0.1
    bin_wall_height_mm: float | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        _check_range("instances_per_object", self.instances_per_object, low=0)
        _check_range("distractors", self.distractors, low=0)
        _check_range("distractor_size_mm", self.distractor_size_mm, low=1.0)
        if not 0.01 <= self.density <= 4.0:
            raise ValueError(f"density must be in [0.01, 4], got {self.density}")
        if self.objects_per_scene is not None and self.objects_per_scene < 1:
            raise ValueError(f"objects_per_scene must be >= 1 or None, got {self.objects_per_scene}")


@dataclass(frozen=True)
class DepthNoiseConfig:
    """Kinect/RealSense-like depth degradation (``enabled=False``: exact depth, only quantised).

    sigma_const_mm, sigma_quad: axial noise std = const + quad * z^2 (z in mm; 1.5e-6 gives
      1.5 mm at 1 m).
    lateral_px: std of a per-pixel lateral resampling shift (nearest neighbour).
    edge_threshold_mm: a depth jump larger than this (or 2 % of z) between neighbours is an
      edge; pixels within ``edge_width_px`` of it are dropped with ``edge_drop_prob``.
    shadow_baseline_mm: projector/second-camera baseline along +x; pixels the projector
      cannot see (stereo/IR shadow left of foreground edges) are dropped. 0 disables.
    dark_threshold: albedo luminance (0..1; of the lit image with ``renderer_lights``) below
      which the drop probability ramps up to ``dark_drop_prob`` (dark surfaces return no signal).
    grazing_deg: surfaces seen at an angle above this (normal vs viewing ray, from depth)
      are dropped with ``grazing_drop_prob``.
    blobs, blob_radius_px: number and radius range of random elliptical dropout blobs.
    disparity_step_px: quantise disparity (f * baseline / z) to this step (Kinect v1: 1/8);
      0 disables (depth is then only quantised to the PNG's depth_scale).
    """

    enabled: bool = True
    sigma_const_mm: float = 0.3
    sigma_quad: float = 1.5e-6
    lateral_px: float = 0.35
    edge_threshold_mm: float = 15.0
    edge_width_px: int = 1
    edge_drop_prob: float = 0.5
    shadow_baseline_mm: float = 50.0
    dark_threshold: float = 0.1
    dark_drop_prob: float = 0.8
    grazing_deg: float = 75.0
    grazing_drop_prob: float = 0.9
    blobs: tuple[int, int] = (0, 3)
    blob_radius_px: tuple[float, float] = (3.0, 15.0)
    disparity_step_px: float = 0.0

    def __post_init__(self) -> None:
        for name in ("edge_drop_prob", "dark_drop_prob", "grazing_drop_prob"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {p}")
        if not 0.0 < self.grazing_deg <= 90.0:
            raise ValueError(f"grazing_deg must be in (0, 90], got {self.grazing_deg}")
        _check_range("blobs", self.blobs, low=0)
        _check_range("blob_radius_px", self.blob_radius_px, low=0.5)


@dataclass(frozen=True)
class ImageNoiseConfig:
    """Colour-image degradation: gamma, white balance, blur, sensor noise."""

    enabled: bool = True
    gamma: tuple[float, float] = (0.85, 1.2)
    white_balance: float = 0.06
    blur_sigma_px: tuple[float, float] = (0.0, 0.9)
    noise_sigma: tuple[float, float] = (1.0, 5.0)
    shot_noise: float = 0.5

    def __post_init__(self) -> None:
        _check_range("gamma", self.gamma, low=0.1)
        _check_range("blur_sigma_px", self.blur_sigma_px, low=0.0)
        _check_range("noise_sigma", self.noise_sigma, low=0.0)


@dataclass(frozen=True)
class LightingConfig:
    """Per-image lighting, applied to the rendered albedo with normals from the exact depth
    (Lambert + Blinn-Phong, no shadows). Intensities are relative (albedo 1 under a light of
    intensity 1 facing it gives full white).

    color_temperature_k: each light's colour temperature is drawn from this range.
    ambient: ambient level. key_intensity, key_elevation_deg: a directional light from a
      random azimuth at this elevation above the support plane. headlight: a directional
      light along the camera axis. extra_lights, extra_intensity: point lights 0.5..1.5 m
      above the scene (intensity at 1 m). specular, shininess: highlights.
    renderer_lights: use pyrender's own lit shading instead (its camera-attached lights; the
      key direction is then ignored). Note: pyrender orders lights by memory address, so with
      extra lights a few pixels can differ by one grey level between runs.
    """

    color_temperature_k: tuple[float, float] = (2700.0, 8000.0)
    ambient: tuple[float, float] = (0.15, 0.45)
    key_intensity: tuple[float, float] = (0.45, 1.0)
    key_elevation_deg: tuple[float, float] = (25.0, 90.0)
    headlight: tuple[float, float] = (0.0, 0.35)
    extra_lights: tuple[int, int] = (0, 2)
    extra_intensity: tuple[float, float] = (0.15, 0.5)
    specular: tuple[float, float] = (0.0, 0.25)
    shininess: tuple[float, float] = (8.0, 64.0)
    renderer_lights: bool = False

    def __post_init__(self) -> None:
        _check_range("color_temperature_k", self.color_temperature_k, low=1000.0, high=40000.0)
        for name in ("ambient", "key_intensity", "headlight", "extra_intensity", "specular"):
            _check_range(name, getattr(self, name), low=0.0)
        _check_range("key_elevation_deg", self.key_elevation_deg, low=0.0, high=90.0)
        _check_range("extra_lights", self.extra_lights, low=0)
        _check_range("shininess", self.shininess, low=1.0)


@dataclass(frozen=True)
class SynthConfig:
    """Settings of ``generate_dataset``.

    num_scenes, images_per_scene: dataset size (scene ids 1.., image ids 0..).
    seed: everything is drawn from it; same seed and inputs -> byte-identical files.
    depth_scale: mm per depth-PNG unit (1.0 = mm as BOP; 0.1 for sub-mm precision).
    units: units of the model files ("mm", "cm", "m", "in" or "auto").
    target_faces: None = render the models as given; else models with more faces are
      decimated to this budget and the decimated mesh is what ``models/`` holds (the GT
      then refers exactly to the exported model).
    detect_symmetry: detect symmetries (``zeropose.mesh.detect_symmetries``) for
      ``models_info.json``, which the BOP pose errors need (about a second per model); kept
      only for models without colour variation (a texture breaks a shape symmetry).
    min_visib_fract: instances below this visible fraction are not counted as targets (BOP19: 0.1).
    split: name of the split folder ("test").
    """

    num_scenes: int = 1
    images_per_scene: int = 4
    seed: int = 0
    depth_scale: float = 1.0
    units: str = "mm"
    target_faces: int | None = None
    detect_symmetry: bool = True
    min_visib_fract: float = 0.1
    split: str = "test"
    camera: CameraConfig = field(default_factory=CameraConfig)
    scene: SceneConfig = field(default_factory=SceneConfig)
    depth_noise: DepthNoiseConfig = field(default_factory=DepthNoiseConfig)
    image_noise: ImageNoiseConfig = field(default_factory=ImageNoiseConfig)
    lighting: LightingConfig = field(default_factory=LightingConfig)

    def __post_init__(self) -> None:
        if self.num_scenes < 1 or self.images_per_scene < 1:
            raise ValueError(f"num_scenes and images_per_scene must be >= 1, got {self.num_scenes}, {self.images_per_scene}")
        if not self.depth_scale > 0:
            raise ValueError(f"depth_scale must be > 0, got {self.depth_scale}")
        if not 0.0 <= self.min_visib_fract <= 1.0:
            raise ValueError(f"min_visib_fract must be in [0, 1], got {self.min_visib_fract}")
        if self.target_faces is not None and self.target_faces < 4:
            raise ValueError(f"target_faces must be >= 4 or None, got {self.target_faces}")
        if not self.split or "/" in self.split:
            raise ValueError(f"split must be a plain folder name, got {self.split!r}")

    def with_overrides(self, **kw) -> "SynthConfig":
        """A copy with top-level fields replaced."""
        return replace(self, **kw)

    def to_dict(self) -> dict:
        """Plain JSON-able dict of all settings."""
        return asdict(self)


__all__ = [
    "MODES",
    "CameraConfig",
    "SceneConfig",
    "DepthNoiseConfig",
    "ImageNoiseConfig",
    "LightingConfig",
    "SynthConfig",
]

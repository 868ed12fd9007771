"""Onboarding configuration."""

from __future__ import annotations

from dataclasses import dataclass, field

from zeropose.registration.config import RegistrationConfig


@dataclass(frozen=True)
class OnboardingConfig:
    """How templates are made for one CAD model.

    num_templates: 6, 12, 42 (default, icosphere level 1), 162 or 642 viewpoints.
    render_size: square template render side, px; the object's circumscribed sphere spans
      ``fill`` of it, seen from ``distance_factor`` x r_O.
    shading: "flat" (colours as stored) or "lit".
    model_points: surface samples kept for fit measures and the overlay.
    """

    num_templates: int = 42
    render_size: int = 256
    crop_size: int = 224
    distance_factor: float = 5.0
    fill: float = 0.9
    shading: str = "flat"
    visual_backend: str = "handcrafted"
    max_template_points: int = 4000
    model_points: int = 4096
    seed: int = 0
    geometry: RegistrationConfig = field(default_factory=RegistrationConfig)

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return asdict(self)

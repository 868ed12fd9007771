"""Onboarding: turn a CAD model into the stored prompt (TemplateSet) the pipeline matches against."""

from zeropose.onboarding.config import OnboardingConfig
from zeropose.onboarding.onboard import (
    OnboardingCancelled,
    OnboardingError,
    OnboardingResult,
    OnboardingTimings,
    onboard,
    onboard_timed,
    template_intrinsics,
)
from zeropose.onboarding.store import (
    TemplateStoreError,
    load_template_set,
    save_template_set,
    template_set_from_bytes,
    template_set_to_bytes,
)
from zeropose.onboarding.template_set import SCHEMA_VERSION, TemplateSet

__all__ = [
    "OnboardingCancelled",
    "OnboardingConfig",
    "OnboardingError",
    "OnboardingResult",
    "OnboardingTimings",
    "SCHEMA_VERSION",
    "TemplateSet",
    "TemplateStoreError",
    "load_template_set",
    "onboard",
    "onboard_timed",
    "save_template_set",
    "template_intrinsics",
    "template_set_from_bytes",
    "template_set_to_bytes",
]

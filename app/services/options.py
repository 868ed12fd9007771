"""Onboarding options accepted at upload, and their mapping to the library's OnboardingConfig."""

from __future__ import annotations

import json
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from app.problems import ProblemError

Units = Literal["mm", "cm", "m", "in", "auto"]


class OnboardingOptions(BaseModel):
    """``options`` form field of ``POST /v1/objects`` (a JSON object)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    num_templates: Literal[6, 42, 162, 642] | None = Field(
        None, description="Template viewpoints (icosphere levels 0..3); default from settings."
    )
    decimate: bool = Field(False, description="Decimate meshes over the face limit instead of rejecting them.")
    shading: Literal["flat", "lit"] = Field("flat", description="Template shading: colours as stored, or lit.")


def parse_options(text: str | None, default_num_templates: int) -> dict[str, Any]:
    """Validate the options JSON; returns the canonical (fully resolved) dict. 422 names the field."""
    raw: Any = {}
    if text not in (None, ""):
        try:
            raw = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ProblemError(422, "invalid_options", f"options is not valid JSON: {exc.msg}", field="options") from None
    if not isinstance(raw, dict):
        raise ProblemError(422, "invalid_options", "options must be a JSON object", field="options")
    try:
        opts = OnboardingOptions.model_validate(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"])
        raise ProblemError(422, "invalid_options", f"options.{loc}: {err['msg']}", field=f"options.{loc}") from None
    out = opts.model_dump()
    if out["num_templates"] is None:
        out["num_templates"] = default_num_templates
    return out


def canonical_json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def onboarding_config(options: dict[str, Any], visual_backend: str):
    """The library's OnboardingConfig for stored (canonical) options."""
    from zeropose.onboarding import OnboardingConfig

    return OnboardingConfig(
        num_templates=int(options["num_templates"]), shading=str(options.get("shading", "flat")),
        visual_backend=visual_backend,
    )

"""Errors raised by the registration stage."""

from __future__ import annotations


class RegistrationError(ValueError):
    """Registration could not produce a pose (too few scene points, no usable candidate).

    The pipeline turns this into "no pose" for the instance.
    """

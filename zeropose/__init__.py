"""ZeroPose: CAD-prompted zero-shot 6D pose estimation (Discovery-Orientation-Registration).

The library has no HTTP in it; the service lives in ``app/``. Conventions (frames, units,
shapes) are stated once in :mod:`zeropose.geometry`.
"""

__version__ = "0.1.0"

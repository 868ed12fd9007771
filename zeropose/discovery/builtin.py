"""Registers the built-in proposal backends. Heavy or optional ones import only when built."""

from __future__ import annotations

from zeropose.discovery.base import PROPOSAL_BACKENDS


@PROPOSAL_BACKENDS.register("rgbd")
def _rgbd(**kwargs):
    from zeropose.discovery.rgbd_segmenter import RGBDSegmenter

    return RGBDSegmenter(**kwargs)


@PROPOSAL_BACKENDS.register("fastsam")
def _fastsam(**kwargs):
    from zeropose.discovery.fastsam import FastSAMBackend

    return FastSAMBackend(**kwargs)


@PROPOSAL_BACKENDS.register("sam")
def _sam(**kwargs):
    from zeropose.discovery.sam import SAMBackend

    return SAMBackend(**kwargs)

"""Errors shared by the GenICam-based backends (GenTL via harvesters, Basler pylon)."""

from __future__ import annotations

from drivers.base import CameraTimeoutError


class IncompleteFrameError(CameraTimeoutError):
    """The device exposed a frame but it arrived incomplete (lost packets, buffer underrun).

    A subclass of :class:`CameraTimeoutError` so the camera counts it as a dropped frame;
    the capture records the view as missing for that trigger and goes on.
    """

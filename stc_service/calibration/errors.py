"""Typed calibration errors: the message says what went wrong and what to do."""

from __future__ import annotations


class CalibrationError(ValueError):
    """Calibration input that cannot give a rig calibration (the CLI prints the message)."""


class BoardSpecError(CalibrationError):
    """A ChArUco board definition that cannot exist (sizes, dictionary, marker count)."""


class InterchangeError(CalibrationError):
    """A calibration file in another tool's format that cannot be read or written."""

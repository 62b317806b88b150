"""The one error a frame's reconstruction raises, with a machine-readable reason.

A caller processing a sequence catches :class:`ReconstructionError`, records
``(frame, error.reason, str(error))`` and goes on with the next frame.
"""

from __future__ import annotations

import enum


class FailureReason(str, enum.Enum):
    """Why a frame could not be reconstructed."""

    EMPTY_FRAME_SET = "empty_frame_set"
    """No images at all, or none of them belongs to a known camera."""
    TOO_FEW_VIEWS = "too_few_views"
    """Fewer usable views than the hull needs."""
    CORRUPTED_IMAGE = "corrupted_image"
    """An image that cannot be used (unreadable, wrong size or type, garbage content)."""
    NO_PERSON = "no_person"
    """The silhouettes or the hull are empty: nobody in the volume."""
    OUTSIDE_VOLUME = "outside_volume"
    """The person reaches past the capture volume (or the cameras' common field of view)."""
    HULL_COLLAPSED = "hull_collapsed"
    """The silhouettes disagree: the hull lost most of what the views see (a part missing
    from several views' silhouettes, e.g. clothing the colour of the backdrop)."""
    MESHING_FAILED = "meshing_failed"
    """Surface reconstruction produced no usable closed body mesh."""


class ReconstructionError(RuntimeError):
    """A frame that cannot be reconstructed; ``reason`` says why, the message what to do."""

    def __init__(self, reason: FailureReason, message: str) -> None:
        super().__init__(f"{reason.value}: {message}")
        self.reason = reason
        self.detail = message

    def __reduce__(self) -> tuple[type[ReconstructionError], tuple[FailureReason, str]]:
        # keeps reason and message when the error crosses a process boundary (Dask workers)
        return (type(self), (self.reason, self.detail))

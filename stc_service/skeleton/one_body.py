"""One person per sequence: the body's proportions measured over the whole take, then every
frame's joints placed with them (the sequence-level second pass).

A take is one body.  Each frame's skeleton is placed on that frame's own mesh, so a length
that the body keeps (the head's distance from the neck, the pelvis' width) still varies from
frame to frame where the placement depends on something that does not keep it: the head joint
is a ring at a fraction of the head's geodesic scale from the head tip, and the tip vertex
jumps between frames (neck-to-head length CV 9.4 % on the clean protocol, 45 % on one take).
This pass measures each such length robustly over the sequence (the median over the confident
frames; left and right pooled where the body is symmetric) and sets it in every frame, moving
only the joint the length is noisy in, along the bone:

* ``head``: the head joint along the neck-to-head line, at the sequence's neck-to-head length;
* ``pelvis``: both hips along their own line, symmetrically about their midpoint, at the
  sequence's hip-to-hip width (the midpoint, and so hip_center, stay);
* ``shoulders``: the same for the shoulder-to-shoulder width (off by default: the clavicles
  move the shoulders with the arms, so the width is not constant in a real take).

Directions stay each frame's own, so the motion is kept; lengths that really change are not
touched (the limbs: a ring placement on a bent limb is what the temporal step sees).

:func:`steady_bones` is the pass the final stage runs on clean input (``AdjustParams.
steady_bones``): every bone of the 19 whose length in a frame is more than a fraction of its
own median over the take away from it is brought back to that fraction, both ends moving half;
the other bones, and the frames where the bone keeps its length, are not touched.  Pure
functions on arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stc_service.skeleton.joints import N_JOINTS, PARENTS, Joint

LengthName = str


@dataclass(frozen=True)
class OneBodyParams:
    """What :func:`one_body_per_sequence` sets.

    head / pelvis / shoulders : set that length to the sequence's (module docstring).
    min_confidence : frames whose two joints are both above this confidence measure a length.
    min_frames : fewer measuring frames than this leave the length alone.
    """

    head: bool = True
    pelvis: bool = True
    shoulders: bool = False
    min_confidence: float = 0.5
    min_frames: int = 3


def _measured(
    joints: np.ndarray, confidence: np.ndarray, a: int, b: int, min_confidence: float
) -> np.ndarray:
    """(T,) distance |joints[:, b] - joints[:, a]|, NaN where either end is missing or weak."""
    length = np.linalg.norm(joints[:, b] - joints[:, a], axis=1)
    ok = (
        np.isfinite(length)
        & (confidence[:, a] > min_confidence)
        & (confidence[:, b] > min_confidence)
    )
    return np.where(ok, length, np.nan)


def sequence_lengths(
    joints: np.ndarray, confidence: np.ndarray, params: OneBodyParams | None = None
) -> dict[str, float]:
    """The body's lengths over the take, metres (NaN where too few frames measure one).

    joints : (T, 20, 3) float, NaN where missing; confidence : (T, 20) float.
    Keys: ``head`` (shoulder_center -> head), ``pelvis`` (hip to hip), ``shoulders``.
    """
    params = params or OneBodyParams()
    pairs = {
        "head": (Joint.SHOULDER_CENTER, Joint.HEAD),
        "pelvis": (Joint.HIP_RIGHT, Joint.HIP_LEFT),
        "shoulders": (Joint.SHOULDER_RIGHT, Joint.SHOULDER_LEFT),
    }
    out = {}
    for name, (a, b) in pairs.items():
        values = _measured(joints, confidence, int(a), int(b), params.min_confidence)
        values = values[np.isfinite(values)]
        out[name] = float(np.median(values)) if len(values) >= params.min_frames else float("nan")
    return out


def _set_length(child: np.ndarray, parent: np.ndarray, length: float) -> np.ndarray:
    """(T, 3) child moved along parent -> child to ``length``; rows with NaN stay."""
    bone = child - parent
    norm = np.linalg.norm(bone, axis=1, keepdims=True)
    ok = np.isfinite(norm[:, 0]) & (norm[:, 0] > 1e-6)
    out = child.copy()
    out[ok] = parent[ok] + bone[ok] / norm[ok] * length
    return out


def _set_width(left: np.ndarray, right: np.ndarray, width: float) -> tuple[np.ndarray, np.ndarray]:
    """(T, 3) pair moved along their own line, about their midpoint, to ``width`` apart."""
    mid = 0.5 * (left + right)
    half = _set_length(left, mid, 0.5 * width)
    ok = np.isfinite(half).all(axis=1) & np.isfinite(mid).all(axis=1)
    new_left, new_right = left.copy(), right.copy()
    new_left[ok] = half[ok]
    new_right[ok] = 2.0 * mid[ok] - half[ok]
    return new_left, new_right


def one_body_per_sequence(
    joints: np.ndarray, confidence: np.ndarray, params: OneBodyParams | None = None
) -> np.ndarray:
    """The second pass: joints (T, 20, 3) with the sequence's own lengths set in every frame.

    confidence : (T, 20); joints NaN where missing stay NaN, and a length that fewer than
    ``params.min_frames`` confident frames measure is left alone."""
    params = params or OneBodyParams()
    out = np.array(joints, dtype=np.float64, copy=True)
    if out.shape[0] == 0:
        return out
    lengths = sequence_lengths(out, confidence, params)
    if params.head and np.isfinite(lengths["head"]):
        out[:, Joint.HEAD] = _set_length(
            out[:, Joint.HEAD], out[:, Joint.SHOULDER_CENTER], lengths["head"]
        )
    for name, left, right in (
        ("pelvis", Joint.HIP_LEFT, Joint.HIP_RIGHT),
        ("shoulders", Joint.SHOULDER_LEFT, Joint.SHOULDER_RIGHT),
    ):
        if getattr(params, name) and np.isfinite(lengths[name]):
            out[:, left], out[:, right] = _set_width(out[:, left], out[:, right], lengths[name])
    return out


NOT_A_BONE = 5.0
"""a "bone" whose median deviation from its own length over the take is above this many
times the tolerance is no bone of a body and is left alone (chosen: on the clean protocol
every bone passes at 5, one cell's did not at 3; independent synthetic joints fail it)"""
STEADY_ROUNDS = 10
"""Gauss-Seidel sweeps over the 19 bones (a joint shared by two off bones settles in a few)"""


def steady_bones(joints: np.ndarray, tolerance: float) -> np.ndarray:
    """joints : (T, 20, 3) -> (T, 20, 3) with every bone within ``tolerance`` (a fraction) of
    its median length over the take.

    A bone further off in a frame is brought to the nearest end of that band by moving both of
    its joints half the way along the bone, so a frame whose placement slipped (a hand ring
    that jumped, a hip offset on a webbed ring) keeps its direction and loses the jump, and a
    bone within the band stays exactly as it was placed.  A pair of joints whose distance
    wanders far more than that over the take (``NOT_A_BONE``) is no bone of a body and is left
    alone.  NaN joints measure and move nothing.
    """
    out = np.array(joints, dtype=np.float64, copy=True)
    if out.shape[0] == 0:
        return out
    lengths = np.full(N_JOINTS, np.nan)
    for j in range(1, N_JOINTS):
        length = np.linalg.norm(out[:, j] - out[:, PARENTS[j]], axis=1)
        if not np.isfinite(length).any():
            continue
        median = float(np.nanmedian(length))
        if median > 0 and np.nanmedian(np.abs(length / median - 1.0)) <= NOT_A_BONE * tolerance:
            lengths[j] = median
    for _ in range(STEADY_ROUNDS):
        for j in range(1, N_JOINTS):
            p = PARENTS[j]
            bone = out[:, j] - out[:, p]
            norm = np.linalg.norm(bone, axis=1)
            ok = np.isfinite(norm) & (norm > 1e-9) & np.isfinite(lengths[j])
            target = np.clip(norm, (1 - tolerance) * lengths[j], (1 + tolerance) * lengths[j])
            off = ok & (target != norm)
            if not off.any():
                continue
            half = 0.5 * ((1.0 - target[off] / norm[off])[:, None] * bone[off])
            out[off, j] -= half
            out[off, p] += half
    return out

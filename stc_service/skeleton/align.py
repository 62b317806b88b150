"""Left/right alignment of a skeleton sequence (STC_METHOD.md §2 and its [choice]).

For each limb pair (arms, legs) separately, a frame's labels are compared with a reference: the
cost of keeping them is Σ ||L_t − L_ref||² + ||R_t − R_ref||² over the pair's joints, the cost of
swapping them is Σ ||L_t − R_ref||² + ||R_t − L_ref||²; the cheaper wins (the full assignment
cost of both limbs, not the left limb alone). The reference is the last *good* aligned position
of each joint, so a missing joint or frame is compared against the last frame it was found in.

Propagation starts at an anchor (the most confident frame whose limbs also move least against
their neighbours, so one garbage frame cannot be the anchor) and runs forward and backward. A
frame whose best cost is far above the sequence's typical frame-to-frame motion is an outlier:
it is labelled by the cheaper assignment but never becomes the reference, so one wildly bad
frame cannot flip the frames after it. Propagation only makes the labels consistent; which of
the two consistent labellings is "left" is then set by the confidence-weighted majority of the
input's own labels (the per-frame extractor is right more often than not).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stc_service.skeleton.joints import LEFT_ARM, LEFT_LEG, N_JOINTS, RIGHT_ARM, RIGHT_LEG
from stc_service.skeleton.l0 import SkeletonArrayError, check_joints

LIMB_PAIRS: tuple[tuple[tuple[int, ...], tuple[int, ...]], ...] = (
    (tuple(LEFT_ARM), tuple(RIGHT_ARM)),
    (tuple(LEFT_LEG), tuple(RIGHT_LEG)),
)
"""(left joints, right joints) of the arms, then the legs; the order of ``swapped``'s columns."""


@dataclass(frozen=True)
class AlignParams:
    """Tuning of the alignment.

    outlier_factor : a frame whose RMS joint distance to the reference (best assignment) is more
        than this times the sequence's median frame-to-frame RMS motion, per frame elapsed, is an
        outlier (labelled, but not used as reference).
    outlier_floor : m, the outlier threshold is never below this per frame elapsed.
    anchor_confidence : frames whose limb-pair confidence is at least this fraction of the best
        one are anchor candidates.
    """

    outlier_factor: float = 6.0
    outlier_floor: float = 0.05
    anchor_confidence: float = 0.9


@dataclass(frozen=True)
class AlignmentResult:
    """Aligned sequence.

    joints : (T, 20, 3) float, limbs relabelled (NaN kept where the input had it).
    confidence : (T, 20) float, permuted along with the joints.
    swapped : (T, 2) bool, [arms, legs] exchanged by the alignment in that frame.
    """

    joints: np.ndarray
    confidence: np.ndarray
    swapped: np.ndarray


def _pair_costs(
    left: np.ndarray, right: np.ndarray, ref_left: np.ndarray, ref_right: np.ndarray
) -> tuple[float, float]:
    """Mean squared distance of keeping and of swapping a limb pair, over comparable joints.

    left, right, ref_left, ref_right : (4, 3) float, NaN where unknown. Returns (keep, swap),
    NaN when no joint can be compared.
    """

    def mean_sq(*pairs: tuple[np.ndarray, np.ndarray]) -> float:
        sq = np.concatenate([np.sum((a - b) ** 2, axis=-1) for a, b in pairs])
        sq = sq[np.isfinite(sq)]
        return float(sq.mean()) if sq.size else float("nan")

    keep = mean_sq((left, ref_left), (right, ref_right))
    swap = mean_sq((left, ref_right), (right, ref_left))
    return keep, swap


def _mean_over_found(squared: np.ndarray) -> np.ndarray:
    """Row means of squared : (n, m) over its finite entries, NaN for rows with none."""
    ok = np.isfinite(squared)
    count = ok.sum(axis=1)
    total = np.where(ok, squared, 0.0).sum(axis=1)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _consecutive_motion(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """motion : (T−1,) RMS joint distance between consecutive frames under the cheaper
    assignment (so it does not depend on the labels), NaN where nothing is comparable.
    left, right : (T, 4, 3)."""

    def sq(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.sum((a - b) ** 2, axis=-1)

    keep = _mean_over_found(np.concatenate([sq(left[1:], left[:-1]), sq(right[1:], right[:-1])], 1))
    swap = _mean_over_found(np.concatenate([sq(left[1:], right[:-1]), sq(right[1:], left[:-1])], 1))
    return np.sqrt(np.fmin(keep, swap))


def _choose_anchor(pair_confidence: np.ndarray, motion: np.ndarray, share: float) -> int:
    """The most confident frame, near-ties (within ``share`` of the best) broken by the least
    mean motion against its neighbours. pair_confidence : (T,); motion : (T−1,)."""
    n_frames = pair_confidence.shape[0]
    neighbour = np.full((n_frames, 2), np.nan)
    neighbour[1:, 0] = motion
    neighbour[:-1, 1] = motion
    local = _mean_over_found(neighbour)
    local = np.where(np.isnan(local), np.inf, local)
    candidates = np.flatnonzero(pair_confidence >= share * pair_confidence.max())
    return int(candidates[np.argmin(local[candidates])])


def _propagate(
    left: np.ndarray,
    right: np.ndarray,
    frames: np.ndarray,
    flips: np.ndarray,
    threshold: float,
) -> None:
    """Decide ``flips`` (T,) bool in place for ``frames`` (anchor first) against a running
    per-joint reference. left, right : (T, 4, 3)."""
    anchor = frames[0]
    ref_left, ref_right = left[anchor].copy(), right[anchor].copy()
    last_seen = np.full(ref_left.shape[0] * 2, anchor)
    for t in frames[1:]:
        keep, swap = _pair_costs(left[t], right[t], ref_left, ref_right)
        if np.isnan(keep) and np.isnan(swap):
            continue
        flips[t] = bool(np.nan_to_num(swap, nan=np.inf) < np.nan_to_num(keep, nan=np.inf))
        cur_left, cur_right = (right[t], left[t]) if flips[t] else (left[t], right[t])
        current = np.concatenate([cur_left, cur_right])
        found = np.all(np.isfinite(current), axis=-1)
        elapsed = float(np.max(np.abs(t - last_seen[found]))) if found.any() else 1.0
        if np.sqrt(min(np.nan_to_num(keep, nan=np.inf), np.nan_to_num(swap, nan=np.inf))) > (
            threshold * max(elapsed, 1.0)
        ):
            continue  # an outlier frame: labelled, but not trusted as the reference
        reference = np.concatenate([ref_left, ref_right])
        reference[found] = current[found]
        last_seen[found] = t
        ref_left, ref_right = reference[: ref_left.shape[0]], reference[ref_left.shape[0] :]


def align_left_right(
    joints: np.ndarray, confidence: np.ndarray | None = None, params: AlignParams | None = None
) -> AlignmentResult:
    """Make left/right labels of arms and legs consistent over the sequence.

    joints : (T, 20, 3) float, NaN for joints not found; confidence : (T, 20) float in [0, 1]
    (None = 1 wherever a joint is found). See the module docstring for the method.
    """
    params = params or AlignParams()
    joints = check_joints(joints)
    n_frames = joints.shape[0]
    found = np.all(np.isfinite(joints), axis=-1)
    if confidence is None:
        confidence = found.astype(float)
    given_conf = np.asarray(confidence, dtype=float)
    if given_conf.shape != (n_frames, N_JOINTS):
        raise SkeletonArrayError(
            f"confidence must be ({n_frames}, {N_JOINTS}) like the joints, got {given_conf.shape}"
        )
    confidence = np.where(found, np.nan_to_num(given_conf, nan=0.0), 0.0)

    out_joints, out_conf = joints.copy(), given_conf.copy()
    swapped = np.zeros((n_frames, len(LIMB_PAIRS)), dtype=bool)
    for pair, (left_idx, right_idx) in enumerate(LIMB_PAIRS):
        both = list(left_idx) + list(right_idx)
        left, right = joints[:, list(left_idx)], joints[:, list(right_idx)]
        pair_conf = confidence[:, both].mean(axis=1)
        if not np.any(pair_conf > 0):
            continue
        motion = _consecutive_motion(left, right) if n_frames > 1 else np.zeros(0)
        typical = float(np.nanmedian(motion)) if np.any(np.isfinite(motion)) else 0.0
        threshold = max(params.outlier_factor * typical, params.outlier_floor)
        anchor = _choose_anchor(pair_conf, motion, params.anchor_confidence)

        flips = np.zeros(n_frames, dtype=bool)
        _propagate(left, right, np.arange(anchor, n_frames), flips, threshold)
        _propagate(left, right, np.arange(anchor, -1, -1), flips, threshold)
        # Labels are now consistent; keep the labelling most of the input agrees with.
        if np.sum(pair_conf[flips]) > np.sum(pair_conf[~flips]):
            flips = ~flips
        swapped[:, pair] = flips
        swap_from = np.array(both)
        swap_to = np.array(list(right_idx) + list(left_idx))
        rows = np.flatnonzero(flips)
        out_joints[np.ix_(rows, swap_from)] = joints[np.ix_(rows, swap_to)]
        out_conf[np.ix_(rows, swap_from)] = given_conf[np.ix_(rows, swap_to)]
    return AlignmentResult(joints=out_joints, confidence=out_conf, swapped=swapped)

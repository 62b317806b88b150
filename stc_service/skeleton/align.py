"""Left/right alignment of a skeleton sequence (STC_METHOD.md §2 and its [choice]).

For each limb pair (arms, legs) separately, a frame's labels are compared with a reference:
the cost of keeping them sums ||L_t − L_ref||² + ||R_t − R_ref||² over the pair's joints, the
cost of swapping them ||L_t − R_ref||² + ||R_t − L_ref||²; the cheaper wins (the full
assignment cost of both limbs, not the left limb alone). Two refinements make this hold up
across gaps and fast motion: positions are taken relative to the pelvis (hip_center, so
walking or jumping does not count as limb motion), and each joint's term is divided by its
expected squared displacement over the frames since the reference saw it, n² + v² g²
(``motion_model``), so the proximal joints (shoulders, hips: slow, well apart) decide and a
hand or foot that swung far during a gap does not. The reference is the last *good* aligned
position of each joint: a missing joint or frame is compared against the last frame it was
found in.

Propagation starts at an anchor (the most confident frame whose limbs also move least against
their neighbours, so one garbage frame cannot be the anchor) and runs forward and backward. A
frame whose best cost is still far off (normalised RMS > ``outlier_factor`` and more than
``outlier_floor`` per elapsed frame) is an outlier: it is labelled by the cheaper assignment
but never becomes the reference, so one wildly bad frame cannot flip the frames after it.
Propagation only makes the labels consistent; which of the two consistent labellings is "left"
is then set by the confidence-weighted majority of the input's own labels (the per-frame
extractor is right more often than not).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stc_service.skeleton.joints import LEFT_ARM, LEFT_LEG, N_JOINTS, RIGHT_ARM, RIGHT_LEG, Joint
from stc_service.skeleton.l0 import SkeletonArrayError, check_joints

LIMB_PAIRS: tuple[tuple[tuple[int, ...], tuple[int, ...]], ...] = (
    (tuple(LEFT_ARM), tuple(RIGHT_ARM)),
    (tuple(LEFT_LEG), tuple(RIGHT_LEG)),
)
"""(left joints, right joints) of the arms, then the legs; the order of ``swapped``'s columns."""


@dataclass(frozen=True)
class AlignParams:
    """Tuning of the alignment.

    outlier_factor : a frame whose best normalised RMS cost exceeds this is an outlier (if it is
        also beyond ``outlier_floor``): labelled, but not used as the reference.
    outlier_floor : m per elapsed frame; frames closer than this to the reference are never
        outliers (static sequences have tiny typical steps).
    min_step : m, floor of a joint's measurement spread in ``motion_model`` (the noise level).
    anchor_confidence : frames whose limb-pair confidence is at least this fraction of the best
        one are anchor candidates.
    """

    outlier_factor: float = 6.0
    outlier_floor: float = 0.05
    min_step: float = 0.005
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


SWAP_ORDER = np.array([4, 5, 6, 7, 0, 1, 2, 3])
"""Index map of a limb pair's 8 joints (left 4, then right 4) with the two sides exchanged."""


def _mean_over_found(values: np.ndarray) -> np.ndarray:
    """Row means of values : (n, m) over their finite entries, NaN for rows with none."""
    ok = np.isfinite(values)
    count = ok.sum(axis=1)
    total = np.where(ok, values, 0.0).sum(axis=1)
    return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def pelvis_track(joints: np.ndarray) -> np.ndarray:
    """pelvis : (T, 3), hip_center where found, else the mean of the found midline joints,
    else interpolated in time (zeros if the sequence has none). joints : (T, 20, 3)."""
    midline = joints[:, [Joint.HIP_CENTER, Joint.SPINE, Joint.SHOULDER_CENTER, Joint.HEAD]]
    pelvis = joints[:, Joint.HIP_CENTER].copy()
    found = np.all(np.isfinite(midline), axis=-1)
    fallback = np.where(found[..., None], midline, 0.0).sum(axis=1) / np.maximum(
        found.sum(axis=1, keepdims=True), 1
    )
    use_fallback = ~found[:, 0] & found.any(axis=1)
    pelvis[use_fallback] = fallback[use_fallback]
    known = np.all(np.isfinite(pelvis), axis=-1)
    if not known.any():
        return np.zeros_like(pelvis)
    frames = np.arange(joints.shape[0])
    for k in range(3):
        pelvis[:, k] = np.interp(frames, frames[known], pelvis[known, k])
    return pelvis


def _pair_distances(pair: np.ndarray, lag: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint distances (T−lag, 8) between frames ``lag`` apart under the cheaper assignment
    of each frame pair, and that assignment's mean squared distance (T−lag,).
    pair : (T, 8, 3)."""
    later, earlier = pair[lag:], pair[:-lag]
    keep = np.sum((later - earlier) ** 2, axis=-1)
    swap = np.sum((later - earlier[:, SWAP_ORDER]) ** 2, axis=-1)
    keep_mean, swap_mean = _mean_over_found(keep), _mean_over_found(swap)
    use_swap = np.nan_to_num(swap_mean, nan=np.inf) < np.nan_to_num(keep_mean, nan=np.inf)
    squared = np.where(use_swap[:, None], swap, keep)
    return np.sqrt(squared), np.fmin(keep_mean, swap_mean)


def _pooled_median(distances: np.ndarray) -> np.ndarray:
    """(4,) median per limb position of distances (n, 8), left and right pooled; NaN if none."""
    pooled = np.concatenate([distances[:, :4], distances[:, 4:]], axis=0)
    out = np.full(4, np.nan)
    for i in range(4):
        column = pooled[:, i][np.isfinite(pooled[:, i])]
        if column.size:
            out[i] = float(np.median(column))
    return out


def motion_model(pair: np.ndarray, floor: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint (8,) measurement spread² and speed² (m², m²/frame²) of a limb pair (T, 8, 3).

    From the median distances over one and two frames, D₁² ≈ n² + v² and D₂² ≈ n² + 4v²: the
    expected squared displacement after g frames is then n² + v² g². Proximal joints (slow,
    pelvis-relative) get a small one, hands and feet a large one. ``floor`` bounds n from below.
    """
    if pair.shape[0] < 3:
        return np.full(8, floor**2), np.zeros(8)
    one = _pooled_median(_pair_distances(pair, 1)[0])
    two = _pooled_median(_pair_distances(pair, 2)[0])
    one = np.where(np.isfinite(one), one, floor)
    two = np.where(np.isfinite(two), two, 2 * one)
    speed_sq = np.maximum((two**2 - one**2) / 3.0, 0.0)
    spread_sq = np.maximum(one**2 - speed_sq, floor**2)
    return np.concatenate([spread_sq, spread_sq]), np.concatenate([speed_sq, speed_sq])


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
    pair: np.ndarray,
    frames: np.ndarray,
    flips: np.ndarray,
    model: tuple[np.ndarray, np.ndarray],
    params: AlignParams,
) -> None:
    """Decide ``flips`` (T,) in place for ``frames`` (anchor first) against a running per-joint
    reference. pair : (T, 8, 3) pelvis-relative; model : ``motion_model``'s output."""
    spread_sq, speed_sq = model
    anchor = frames[0]
    reference = pair[anchor].copy()
    last_seen = np.full(8, anchor)
    for t in frames[1:]:
        current = pair[t]
        found = np.all(np.isfinite(current), axis=-1)
        if not found.any():
            continue
        gap = np.maximum(np.abs(t - last_seen), 1).astype(float)
        keep_sq = np.sum((current - reference) ** 2, axis=-1)
        swap_sq = np.sum((current - reference[SWAP_ORDER]) ** 2, axis=-1)
        expected = spread_sq + speed_sq * gap**2
        keep = _mean_over_found((keep_sq / expected)[None])[0]
        swap = _mean_over_found((swap_sq / expected[SWAP_ORDER])[None])[0]
        if np.isnan(keep) and np.isnan(swap):
            continue
        flips[t] = bool(np.nan_to_num(swap, nan=np.inf) < np.nan_to_num(keep, nan=np.inf))
        best, best_sq = (swap, swap_sq) if flips[t] else (keep, keep_sq)
        labelled = current[SWAP_ORDER] if flips[t] else current
        seen = found[SWAP_ORDER] if flips[t] else found
        distance = np.sqrt(_mean_over_found(best_sq[None])[0])
        elapsed = float(np.max(gap[seen]))
        if np.sqrt(best) > params.outlier_factor and distance > params.outlier_floor * elapsed:
            continue  # an outlier frame: labelled, but not trusted as the reference
        reference[seen] = labelled[seen]
        last_seen[seen] = t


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
    pelvis = pelvis_track(joints)
    for pair_index, (left_idx, right_idx) in enumerate(LIMB_PAIRS):
        both = list(left_idx) + list(right_idx)
        pair = joints[:, both] - pelvis[:, None, :]
        pair_conf = confidence[:, both].mean(axis=1)
        if not np.any(pair_conf > 0):
            continue
        motion = _pair_distances(pair, 1)[1] if n_frames > 1 else np.zeros(0)
        model = motion_model(pair, params.min_step)
        anchor = _choose_anchor(pair_conf, np.sqrt(motion), params.anchor_confidence)

        flips = np.zeros(n_frames, dtype=bool)
        _propagate(pair, np.arange(anchor, n_frames), flips, model, params)
        _propagate(pair, np.arange(anchor, -1, -1), flips, model, params)
        # Labels are now consistent; keep the labelling most of the input agrees with.
        if np.sum(pair_conf[flips]) > np.sum(pair_conf[~flips]):
            flips = ~flips
        swapped[:, pair_index] = flips
        swap_from = np.array(both)
        swap_to = np.array(list(right_idx) + list(left_idx))
        rows = np.flatnonzero(flips)
        out_joints[np.ix_(rows, swap_from)] = joints[np.ix_(rows, swap_to)]
        out_conf[np.ix_(rows, swap_from)] = given_conf[np.ix_(rows, swap_to)]
    return AlignmentResult(joints=out_joints, confidence=out_conf, swapped=swapped)

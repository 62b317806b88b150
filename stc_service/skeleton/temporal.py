"""Temporal clean-up of an aligned skeleton sequence, around the paper's L0 model.

``adjust_sequence`` turns the aligned initial skeletons into the ``final`` stage (no NaN):

2b. **One body** (``one_body.py``), on the entries the rejection kept: the head's distance
   from the neck and the pelvis' width measured over the whole take (medians over the
   confident frames) and set in every frame, along each frame's own bone directions;
   skipped on clean data (σ̂ < ``min_noise``) like steps 3 and 5. Off by default
   (``AdjustParams.one_body=None``): on noisy input step 5 already sets every bone to its
   median length and did better (head 2.7 against 3.3 mm on a synthetic take), on clean
   meshes it cost 0.005 cm and 0.01 m/s² (tests/test_skeleton_sequence.py).
1. **Missing data**: a joint is missing where it is NaN or its confidence is ≤
   ``min_confidence``; its data weight is 0 (the confidence otherwise).
2. **Outlier rejection**: each joint is compared with a robust prediction from its neighbouring
   frames (median of straight lines through pairs of them); an entry further than
   max(``outlier_factor`` × the median distance, ``outlier_floor``) whose bones are also off
   their median lengths gets weight 0 (real fast motion keeps its bone lengths), and so does a
   whole frame when more than ``frame_outlier_share`` of its joints are that far. The L0 model
   cannot do this itself: it keeps a garbage frame as a spike, which costs only a few breaks.
3. **L0 model** (``l0.py``, the paper's, group-sparse, HQS + exact refit) on the surviving
   weights, with α tied to the measured noise, α = 1 / (``l0_noise_factor`` · σ̂)²; it fills
   the gaps and marks where trajectories break. Skipped on clean data (σ̂ < ``min_noise``),
   where it could only flatten real motion below the noise floor.
4. **Jitter smoothing**, which L0 does not do (STC_METHOD.md §3, "Measured"): a weighted
   Whittaker smoother per joint on the L0 output, (W + μ_j DᵀD) X_j = W Z_j, with the same
   banded solver; gaps (W = 0) get its smooth (discrete cubic-spline) fill. μ_j is chosen per
   joint by generalised cross-validation, so slow joints are smoothed more than fast ones and a
   clean sequence is barely touched; below σ̂ = ``min_noise`` only the gaps are filled,
   except in joints that jitter on their own (σ̂_j ≥ ``min_noise`` with alternating third
   differences, :func:`jittery_joints`; on a visual hull of the tall-male body walking the
   shoulders and knees do: acceleration error 12.4 -> 3.3 m/s²).
5. **Bone lengths**: bones set to their median lengths over the sequence by a few rounds of
   symmetric projection (both ends move), which keeps errors local, unlike a parent-to-child
   projection that carries every correction down to the hands and feet. Skipped on clean
   data (σ̂ < ``min_noise``): per-frame mesh skeletons do not keep their bone lengths exactly,
   and projecting them frame by frame adds jitter (measured on clean simulated mesh
   sequences, tests/test_skeleton_sequence.py: acceleration error up to 16 % worse).
   There, instead (``steady_bones``, on by default), only a bone more than 2 % off its own
   median length over the take is brought back to 2 % (``one_body.steady_bones``): on the
   clean protocol (135 cells held out) the worst bone of a cell 10.3 -> 1.8 % CV, MPJPE 1.737
   -> 1.735 cm (docs/skeleton-method.md).
6. **Filling**: a joint never observed copies its parent (the root: the mean of the others).

``AdjustParams.paper()`` is the paper's form: the L0 model with its ε/β parent term, per
coordinate, plain HQS, and no rejection, smoothing or bone-length step (L0 fills the gaps).

Noise: σ̂ (per axis) is estimated from third differences, median |Δ³x| / (0.6745 √20) per
joint, and the lower quartile over the joints (fast joints' real motion inflates theirs).

Calibration, reproduced by ``benchmarks/bench_l0.py --calibrate``: the synthetic motions of
``tests/skeleton_synth.py`` (walk + arm raise, jumping jacks, reach-and-hold) with seeds 100-102
(the tests use seeds below 100), 150 frames at 30 fps, per-axis noise 0, 0.5, 1 and 2 cm, both
noise-only and corrupted as in the tests (10 % swapped frames, 5 % missing, one garbage frame,
then ``align_left_right``). Each knob was swept with the others at their defaults. At 1 cm
noise (raw MPJPE 1.6 cm, acceleration error 35 m/s²) the defaults give 0.56 cm / 1.6 m/s².
Measured there, per knob (MPJPE cm / accel m/s² at 1 cm noise):

- smoothing off 1.30 / 27.5; a fixed μ = 1 or 10: 0.73 / 4.1 and 0.72 / 1.6 (GCV per joint wins);
- bone lengths parent-to-child 0.76 / 1.8, off 0.66 / 1.7 (symmetric wins);
- ε (paper β) 0.02: 0.74, 0.05: 1.29 — this truth carries no along-limb bias for the parent
  term to correct, so ε = 0; it should be recalibrated on mesh-derived initial skeletons;
- L0 α factor 1-3: no change, 5: 0.59 / 2.0, 10: 1.54 / 4.2; solved more exactly (``prune``)
  at factor 2: 0.69 / 3.7 — the L0 model flattens smooth motion into straight pieces;
- relaxing the smoother at L0 breaks (with factor 10): 0.3 → 1.63 / 8.1, 0 → 2.06 / 23.9;
- robust L0 instead of the rejection step: 1.05 / 2.8;
- outlier factor 3-8, floor 3-10 cm, min_noise 0.5-2 mm: no change on these sequences.

So on these sequences rejection + smoothing + bone lengths do the work; the L0 step, at the
setting where it does no harm, changes nothing measurable and is kept as the paper's model.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from stc_service.skeleton.joints import N_JOINTS, PARENTS
from stc_service.skeleton.l0 import (
    PAPER_BETA,
    L0Params,
    SkeletonArrayError,
    check_joints,
    l0_solve,
    median_bone_lengths,
    project_bone_lengths,
    solve_penalised,
)
from stc_service.skeleton.one_body import OneBodyParams, one_body_per_sequence, steady_bones

BoneMode = Literal["off", "symmetric", "parent_to_child"]

GAP_FILL_STRENGTH = 1e-6
"""μ used on clean data: observed frames are kept (to ~1e-6 relative), gaps get the
smoothest (discrete cubic-spline) fill."""


class AdjustError(ValueError):
    """The sequence cannot be adjusted (e.g. no joint was ever found)."""


def _nan_median_last(values: np.ndarray) -> np.ndarray:
    """Median over the last axis ignoring NaN (NaN where all are NaN), without warnings."""
    ordered = np.sort(values, axis=-1)  # NaN sort last
    count = np.sum(np.isfinite(values), axis=-1)
    size = values.shape[-1]
    lo = np.clip((count - 1) // 2, 0, size - 1)
    hi = np.clip(count // 2, 0, size - 1)
    med = 0.5 * (
        np.take_along_axis(ordered, lo[..., None], -1)[..., 0]
        + np.take_along_axis(ordered, hi[..., None], -1)[..., 0]
    )
    return np.where(count > 0, med, np.nan)


# ---------------------------------------------------------------------------------------------
# Noise estimate


def joint_noise(joints: np.ndarray, observed: np.ndarray | None = None) -> np.ndarray:
    """Per-joint, per-axis noise σ̂_j (m) of joints : (T, 20, 3) from third differences.

    σ̂_j = median |Δ³x| / (0.6745 √20) over the joint's observed runs of 4 frames (exact for
    white noise on a quadratic trajectory).  observed : (T, 20) bool (default: the finite
    entries).  Returns (20,) float, NaN where a joint has no run of 4 observed frames.
    """
    d3, _ = _third_differences(joints, observed)
    if d3 is None:
        return np.full(N_JOINTS, np.nan)
    per_joint = _nan_median_last(np.moveaxis(np.abs(d3), 0, -1).reshape(N_JOINTS, -1))
    return np.asarray(per_joint / (0.6745 * np.sqrt(20.0)))


def jittery_joints(
    joints: np.ndarray, observed: np.ndarray, min_noise: float, max_correlation: float = -0.5
) -> np.ndarray:
    """Joints : (T, 20, 3) whose frame-to-frame wobble is noise, not motion: (20,) bool.

    A joint jitters when its σ̂_j reaches ``min_noise`` and its third differences alternate
    (lag-1 correlation at most ``max_correlation``; white noise gives -0.75).  Real fast
    motion (a hand, a hop) raises σ̂_j too, but its third differences change smoothly.
    """
    d3, ok = _third_differences(joints, observed)
    out = np.zeros(N_JOINTS, dtype=bool)
    if d3 is None or d3.shape[0] < 3:
        return out
    sigma = joint_noise(joints, observed)
    both = ok[1:] & ok[:-1]  # (T-4, 20)
    a, b = d3[1:], d3[:-1]
    for j in np.flatnonzero(sigma >= min_noise):
        pairs = both[:, j]
        if pairs.sum() < 2:
            continue
        x, y = a[pairs, j].reshape(-1), b[pairs, j].reshape(-1)
        denom = float(np.sqrt((x @ x) * (y @ y)))
        out[j] = denom > 0 and float(x @ y) / denom <= max_correlation
    return out


def _third_differences(
    joints: np.ndarray, observed: np.ndarray | None
) -> tuple[np.ndarray | None, np.ndarray]:
    """Δ³ of joints : (T, 20, 3) where 4 frames in a row are observed (NaN elsewhere), and
    that mask (T-3, 20); (None, empty) below 4 frames."""
    if observed is None:
        observed = np.all(np.isfinite(joints), axis=-1)
    if joints.shape[0] < 4:
        return None, np.zeros((0, N_JOINTS), dtype=bool)
    d3 = joints[3:] - 3 * joints[2:-1] + 3 * joints[1:-2] - joints[:-3]
    ok = observed[3:] & observed[2:-1] & observed[1:-2] & observed[:-3]
    return np.where(ok[..., None], d3, np.nan), ok


def estimate_noise(
    joints: np.ndarray, observed: np.ndarray | None = None, quantile: float = 0.25
) -> float:
    """Per-axis noise σ̂ (m) of the whole sequence: the ``quantile`` of :func:`joint_noise`,
    because real motion inflates the estimate of fast joints (hands, feet) while sensor or
    reconstruction noise is shared.  0 when nothing can be estimated."""
    per_joint = joint_noise(joints, observed)
    per_joint = per_joint[np.isfinite(per_joint)]
    if per_joint.size == 0:
        return 0.0
    return float(np.quantile(per_joint, quantile))


# ---------------------------------------------------------------------------------------------
# Outlier rejection


PREDICTION_PAIRS: tuple[tuple[int, int], ...] = (
    (-1, 1),
    (-2, 1),
    (-1, 2),
    (-2, 2),
    (-2, -1),
    (1, 2),
)
"""Frame offsets (a, b) whose straight line predicts frame t in ``robust_prediction``."""


def robust_prediction(joints: np.ndarray, usable: np.ndarray) -> np.ndarray:
    """Each frame predicted from its neighbours only: prediction : (T, 20, 3).

    The median over ``PREDICTION_PAIRS`` of the straight line through frames t+a and t+b
    (evaluated at t), using only ``usable`` (T, 20) entries; NaN where no pair is available.
    Linear predictions follow fast motion (a running median lags it by up to a frame).
    """
    n_frames = joints.shape[0]
    values = np.where(usable[..., None], joints, np.nan)
    reach = max(max(abs(a), abs(b)) for a, b in PREDICTION_PAIRS)
    pad = np.full((reach,) + values.shape[1:], np.nan)
    padded = np.concatenate([pad, values, pad])
    frames = np.arange(n_frames) + reach
    candidates = []
    for a, b in PREDICTION_PAIRS:
        xa, xb = padded[frames + a], padded[frames + b]
        candidates.append((b * xa - a * xb) / (b - a))
    return _nan_median_last(np.stack(candidates, axis=-1))


def broken_bones(
    joints: np.ndarray, observed: np.ndarray, factor: float = 5.0, floor: float = 0.03
) -> np.ndarray:
    """Joints touching a bone far from its median length: broken : (T, 20) bool.

    joints : (T, 20, 3); observed : (T, 20) bool. A bone is off in a frame when its length
    differs from the bone's median over the sequence by more than max(factor × 1.4826 × its
    median absolute deviation, floor) metres; both its joints are then marked.
    """
    children = np.arange(1, N_JOINTS)
    parents = PARENTS[children]
    both = observed[:, children] & observed[:, parents]
    length = np.linalg.norm(joints[:, children] - joints[:, parents], axis=-1)
    length = np.where(both, length, np.nan)
    median = _nan_median_last(length.T)
    deviation = np.abs(length - median)
    spread = 1.4826 * _nan_median_last(deviation.T)
    threshold = np.maximum(factor * np.nan_to_num(spread, nan=0.0), floor)
    with np.errstate(invalid="ignore"):
        off = both & (deviation > threshold)
    broken = np.zeros(observed.shape, dtype=bool)
    broken[:, children] |= off
    for bone, parent in enumerate(parents):
        broken[:, parent] |= off[:, bone]
    return broken


def reject_outliers(
    joints: np.ndarray,
    observed: np.ndarray,
    factor: float = 5.0,
    floor: float = 0.06,
    frame_share: float = 0.5,
    n_passes: int = 3,
) -> np.ndarray:
    """Entries that jump away from their neighbours: rejected : (T, 20) bool.

    joints : (T, 20, 3); observed : (T, 20) bool. An entry *deviates* when its distance to
    ``robust_prediction`` exceeds max(factor × the median distance, floor) metres. A joint is
    rejected when it deviates and one of its bones is off its median length
    (``broken_bones``): real fast motion (a foot swing, a hand whip) keeps its bone lengths, a
    mis-placed joint does not. A frame where more than ``frame_share`` of the observed joints
    deviate is rejected whole (bones or not: the body cannot jump). Each pass predicts from the
    entries the previous pass kept and re-judges every observed entry, so a good frame next to
    a garbage one is rejected at most temporarily.
    """
    rejected = np.zeros(observed.shape, dtype=bool)
    broken = broken_bones(joints, observed)
    for _ in range(n_passes):
        prediction = robust_prediction(joints, observed & ~rejected)
        offset = np.where(observed[..., None], joints - prediction, np.nan)
        distance = np.linalg.norm(offset, axis=-1)
        valid = observed & np.isfinite(distance)
        if not valid.any():
            break
        threshold = max(factor * float(np.median(distance[valid])), floor)
        deviates = valid & (distance > threshold)
        now = deviates & broken
        n_seen = observed.sum(axis=1)
        whole = deviates.sum(axis=1) > frame_share * np.maximum(n_seen, 1)
        now[whole] = observed[whole]
        if np.array_equal(now, rejected):
            break
        rejected = now
    return rejected


# ---------------------------------------------------------------------------------------------
# Jitter smoothing


def _penalty_eigenvalues(n_frames: int) -> np.ndarray:
    """Approximate eigenvalues (n,) of DᵀD (cosine basis): (2 − 2 cos(πk/n))²."""
    k = np.arange(n_frames)
    return (2.0 - 2.0 * np.cos(np.pi * k / n_frames)) ** 2


def whittaker_smooth(
    joints: np.ndarray,
    weights: np.ndarray,
    strength: np.ndarray | float,
    row_scale: np.ndarray | None = None,
) -> np.ndarray:
    """Weighted second-difference (Whittaker / Tikhonov) smoother with gap filling.

    Minimises Σ_t w_tj ||x_tj − z_tj||² + μ_j Σ_t s_tj ||(D x_j)_t||² per joint.
    joints : (T, 20, 3), NaN allowed where the weight is 0; weights : (T, 20) ≥ 0;
    strength : μ, scalar or (20,); row_scale : (T, 20) factors s on D's rows (default 1).
    Returns (T, 20, 3); a joint with no weight anywhere is NaN; T < 3 returns the input.
    """
    n_frames = joints.shape[0]
    mu = np.broadcast_to(np.asarray(strength, dtype=float), (N_JOINTS,))
    out = np.full_like(joints, np.nan)
    data = np.where(weights[..., None] > 0, joints, 0.0)
    for j in range(N_JOINTS):
        w = weights[:, j]
        if not np.any(w > 0):
            continue
        if n_frames < 3 or mu[j] <= 0:
            out[:, j] = np.where(w[:, None] > 0, joints[:, j], np.nan)
            continue
        rows = mu[j] * (np.ones(n_frames) if row_scale is None else row_scale[:, j])
        # A vanishing ridge keeps the system definite when fewer than 2 frames carry data.
        ridge = 1e-9 * max(float(w.max()), 1e-12)
        out[:, j] = solve_penalised(w + ridge, rows, w[:, None] * data[:, j])
    return out


def gcv_strength(
    joints: np.ndarray,
    weights: np.ndarray,
    candidates: np.ndarray,
    row_scale: np.ndarray | None = None,
) -> np.ndarray:
    """Per-joint μ : (20,) minimising generalised cross-validation over ``candidates``.

    GCV(μ) = n · RSS(μ) / (n − tr H(μ))², RSS the weighted residual of the smoother and tr H
    from the cosine-basis eigenvalues of DᵀD scaled by the share of observed frames (an
    approximation; exact for a fully observed, uniformly weighted trajectory away from the
    ends). joints : (T, 20, 3); weights : (T, 20).
    """
    n_frames = joints.shape[0]
    best = np.zeros(N_JOINTS)
    if n_frames < 4:
        return best
    eig = _penalty_eigenvalues(n_frames)
    scores = np.full((candidates.size, N_JOINTS), np.inf)
    for i, mu in enumerate(candidates):
        smoothed = whittaker_smooth(joints, weights, float(mu), row_scale)
        for j in range(N_JOINTS):
            w = weights[:, j]
            seen = w > 0
            n_seen = int(seen.sum())
            if n_seen < 4:
                continue
            share = n_seen / n_frames
            w_mean = float(w[seen].mean())
            trace = float(np.sum(share * w_mean / (share * w_mean + mu * eig)))
            resid = np.sum(w[seen, None] * (smoothed[seen, j] - joints[seen, j]) ** 2)
            dof = 3 * max(n_seen - trace, 1e-9)
            scores[i, j] = 3 * n_seen * float(resid) / dof**2
    for j in range(N_JOINTS):
        if np.all(np.isinf(scores[:, j])):
            continue
        best[j] = candidates[int(np.argmin(scores[:, j]))]
    return best


# ---------------------------------------------------------------------------------------------
# Bone lengths and filling


def enforce_bone_lengths(joints: np.ndarray, lengths: np.ndarray, n_rounds: int = 10) -> np.ndarray:
    """Bring every bone to ``lengths`` (20,) by symmetric projection (both ends move half).

    joints : (T, 20, 3) float, NaN joints are left alone. ``n_rounds`` Gauss-Seidel sweeps over
    the 19 bones; the tree converges in a few.
    """
    out = joints.copy()
    for _ in range(n_rounds):
        for j in range(1, N_JOINTS):
            p = PARENTS[j]
            bone = out[:, j] - out[:, p]
            norm = np.linalg.norm(bone, axis=-1, keepdims=True)
            ok = (norm > 1e-9) & np.isfinite(norm) & np.isfinite(lengths[j])
            correction = np.where(ok, 0.5 * (1 - lengths[j] / np.where(ok, norm, 1.0)) * bone, 0)
            out[:, j] -= correction
            out[:, p] += correction
    return out


def fill_unobserved(joints: np.ndarray) -> np.ndarray:
    """Give every all-NaN joint column of joints : (T, 20, 3) its parent's trajectory (the root:
    the mean of the found joints); raises ``AdjustError`` if no joint was ever found."""
    out = joints.copy()
    found = np.all(np.isfinite(out), axis=-1)
    if not found.any():
        raise AdjustError("no joint was found in any frame: nothing to adjust")
    missing_anywhere = ~found
    if missing_anywhere[:, 0].any():
        counts = found.sum(axis=1, keepdims=True)
        total = np.where(found[..., None], out, 0.0).sum(axis=1)
        mean = np.where(counts > 0, total / np.maximum(counts, 1), np.nan)
        out[missing_anywhere[:, 0], 0] = mean[missing_anywhere[:, 0]]
    for j in range(1, N_JOINTS):
        gap = ~np.all(np.isfinite(out[:, j]), axis=-1)
        out[gap, j] = out[gap, PARENTS[j]]
    if not np.all(np.isfinite(out)):
        # frames with nothing at all: hold the nearest complete frame
        complete = np.flatnonzero(np.all(np.isfinite(out), axis=(1, 2)))
        frames = np.arange(out.shape[0])
        nearest = complete[np.clip(np.searchsorted(complete, frames), 0, complete.size - 1)]
        bad = ~np.all(np.isfinite(out), axis=(1, 2))
        out[bad] = out[nearest[bad]]
    return out


# ---------------------------------------------------------------------------------------------
# The sequence adjustment


def _default_gcv_grid() -> tuple[float, ...]:
    return tuple(float(v) for v in np.logspace(-2, 4, 19))


@dataclass(frozen=True)
class AdjustParams:
    """What ``adjust_sequence`` does; the defaults are calibrated (module docstring).

    min_confidence : joints at or below this confidence are missing.
    use_confidence : weight the data terms by confidence (else 1 for every found joint).
    reject_outliers, outlier_factor, outlier_floor, frame_outlier_share :
        step 2 (``reject_outliers``).
    l0 : the L0 model's parameters (its ``alpha`` is used only when ``l0_noise_factor`` is
        None); None skips step 3.
    l0_noise_factor : α = 1 / (factor · σ̂)² (None: use ``l0.alpha`` as given).
    smoothing : run step 4. smoothing_strength : fixed μ (None: per-joint GCV over gcv_grid).
    break_relax : factor on the smoothness penalty at L0 breaks (1 = ignore the breaks).
    min_noise : m; below this σ̂ the sequence is taken as clean (only gaps are filled).
    bone_lengths : "symmetric" (default), "parent_to_child" or "off".
    one_body : step 2b, the sequence's own head length and pelvis width set in every frame
        (``one_body.py``); None (default) skips it: measured no better than step 5 on noisy
        input and slightly worse on clean input (docs/skeleton-method.md).
    steady_bones : step 5 on clean data (where the full projection is skipped): a bone off
        its median length over the take by more than this fraction is brought back to it
        (``one_body.steady_bones``); None skips it.
    """

    min_confidence: float = 0.0
    use_confidence: bool = True
    reject_outliers: bool = True
    outlier_factor: float = 5.0
    outlier_floor: float = 0.06
    frame_outlier_share: float = 0.5
    l0: L0Params | None = field(default_factory=lambda: L0Params(group_sparse=True, prune=False))
    l0_noise_factor: float | None = 2.0
    smoothing: bool = True
    smoothing_strength: float | None = None
    gcv_grid: tuple[float, ...] = field(default_factory=_default_gcv_grid)
    break_relax: float = 1.0
    min_noise: float = 0.001
    bone_lengths: BoneMode = "symmetric"
    one_body: OneBodyParams | None = None
    steady_bones: float | None = 0.02

    @classmethod
    def paper(cls, alpha: float = 2500.0, epsilon: float = 0.02) -> AdjustParams:
        """The paper's model alone: L0 with the ε/β parent term, per coordinate, solved by
        plain HQS (no refit), no rejection, smoothing or bone-length step.

        The paper gives no values: α = 1/(2 cm)² and ε = 0.02 are illustrative."""
        return cls(
            use_confidence=False,
            reject_outliers=False,
            l0=L0Params(alpha=alpha, epsilon=epsilon, beta=PAPER_BETA, refit=False),
            l0_noise_factor=None,
            smoothing=False,
            bone_lengths="off",
            steady_bones=None,
        )


@dataclass(frozen=True)
class AdjustResult:
    """The adjusted sequence and what was done to it.

    joints : (T, 20, 3) float, the ``final`` stage: no NaN.
    weights : (T, 20) float, data weights after rejection (0 = filled, not measured).
    rejected : (T, 20) bool, entries the outlier step removed.
    breaks : (T, 20) bool, L0 breaks (all False without the L0 step).
    noise_sigma : σ̂, m per axis; l0_alpha : α used (NaN without L0);
    smoothing_strength : (20,) μ per joint (0 = not smoothed).
    """

    joints: np.ndarray
    weights: np.ndarray
    rejected: np.ndarray
    breaks: np.ndarray
    noise_sigma: float
    l0_alpha: float
    smoothing_strength: np.ndarray


def adjust_sequence(
    joints: np.ndarray, confidence: np.ndarray | None = None, params: AdjustParams | None = None
) -> AdjustResult:
    """Aligned joints : (T, 20, 3) (NaN = not found) and confidence : (T, 20) in [0, 1] (None =
    1 where found) → the final sequence; see the module docstring for the steps."""
    params = params or AdjustParams()
    x = check_joints(joints)
    n_frames = x.shape[0]
    found = np.all(np.isfinite(x), axis=-1)
    if confidence is None:
        conf = found.astype(float)
    else:
        conf = np.nan_to_num(np.asarray(confidence, dtype=float), nan=0.0)
        if conf.shape != (n_frames, N_JOINTS):
            raise SkeletonArrayError(
                f"confidence must be ({n_frames}, {N_JOINTS}) like the joints, got {conf.shape}"
            )
    observed = found & (conf > params.min_confidence)
    if not observed.any():
        raise AdjustError(
            "no joint is found with confidence above min_confidence: nothing to adjust "
            "(check the per-frame skeletons, or lower AdjustParams.min_confidence)"
        )
    weights = np.where(observed, np.clip(conf, 0.0, 1.0) if params.use_confidence else 1.0, 0.0)

    rejected = np.zeros_like(observed)
    if params.reject_outliers and n_frames >= 3:
        rejected = reject_outliers(
            x,
            observed,
            params.outlier_factor,
            params.outlier_floor,
            params.frame_outlier_share,
        )
        weights = np.where(rejected, 0.0, weights)
    kept = weights > 0
    data = np.where(kept[..., None], x, np.nan)
    sigma = estimate_noise(data, kept)
    quiet = ~jittery_joints(data, kept, params.min_noise)
    if params.one_body is not None and sigma >= params.min_noise:
        # after the rejection: an outlier frame's hips measure nothing and are not moved;
        # clean sequences are left alone (on clean meshes it cost 0.005 cm and 0.01 m/s²)
        data = one_body_per_sequence(data, np.where(kept, conf, 0.0), params.one_body)

    current = data
    breaks = np.zeros_like(observed)
    alpha = float("nan")
    clean = sigma < params.min_noise
    # On clean data L0 would only flatten real micro-motion below the noise floor: skip it.
    if params.l0 is not None and not (clean and params.l0_noise_factor is not None):
        l0_params = params.l0
        if params.l0_noise_factor is not None:
            scale = params.l0_noise_factor * max(sigma, 1e-4)
            l0_params = replace(l0_params, alpha=1.0 / scale**2)
        alpha = l0_params.alpha
        solved = l0_solve(current, l0_params, weights)
        current, breaks = solved.joints, solved.breaks
        if l0_params.robust:
            # Entries the robust model dropped are gaps for the next steps too.
            weights = np.where(solved.weights > 0, weights, 0.0)

    strength = np.zeros(N_JOINTS)
    if params.smoothing and n_frames >= 3:
        source = current  # the L0 output where it ran (same as the data at α → ∞), else data
        row_scale = np.where(breaks, params.break_relax, 1.0)
        if clean:
            # Clean data: keep them, and only fill the gaps (a vanishing penalty); a joint
            # that jitters on its own (a trimmed ring, an offset joint on a webbed mesh)
            # still gets its cross-validated smoothing.
            strength = np.full(N_JOINTS, GAP_FILL_STRENGTH)
            if not quiet.all():
                gcv = gcv_strength(source, weights, np.asarray(params.gcv_grid), row_scale)
                strength = np.where(quiet, GAP_FILL_STRENGTH, gcv)
        elif params.smoothing_strength is None:
            strength = gcv_strength(source, weights, np.asarray(params.gcv_grid), row_scale)
        else:
            strength = np.full(N_JOINTS, params.smoothing_strength)
        smoothed = whittaker_smooth(source, weights, strength, row_scale)
        current = np.where(np.isfinite(smoothed), smoothed, current)

    if params.bone_lengths != "off" and not clean:
        lengths = median_bone_lengths(current)
        if params.bone_lengths == "symmetric":
            current = enforce_bone_lengths(current, lengths)
        else:
            current = project_bone_lengths(current, lengths)
    elif clean and params.steady_bones is not None:
        # a take is one body: on clean input only the frames whose bone slipped move
        current = steady_bones(current, params.steady_bones)

    if not np.all(np.isfinite(current)):
        current = fill_unobserved(current)
    return AdjustResult(
        joints=current,
        weights=weights,
        rejected=rejected,
        breaks=breaks,
        noise_sigma=sigma,
        l0_alpha=alpha,
        smoothing_strength=strength,
    )

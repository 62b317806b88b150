"""Evaluation of a skeleton sequence against ground truth: MPJPE, PCK, completeness, swaps, jitter.

All distances are in metres (the world frame); acceleration in m/s². A joint of ``pred`` is
*found* when all three of its coordinates are finite; ground-truth entries that are not finite are
left out of every count.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from stc_service.skeleton.joints import (
    JOINT_NAMES,
    LEFT_ARM,
    LEFT_LEG,
    N_JOINTS,
    RIGHT_ARM,
    RIGHT_LEG,
)


class MetricsInputError(ValueError):
    """The arrays given to ``evaluate`` do not have matching (T, 20, 3) shapes."""


@dataclass(frozen=True)
class EvalReport:
    """Figures of one predicted sequence against its ground truth.

    mpjpe : mean per-joint position error over found joints, m (NaN if none found).
    per_joint_mpjpe : (20,) float, m (NaN for a joint never found).
    per_joint_completeness : (20,) float, fraction of frames the joint was found.
    pck_5cm, pck_10cm : fraction of all ground-truth joints found *and* within 5 / 10 cm.
    completeness : fraction of all ground-truth joints found.
    swap_rate_arms, swap_rate_legs : fraction of evaluable frames where a limb of ``pred`` is
        closer to the opposite ground-truth limb than to its own.
    accel_error : mean ||Δ²pred − Δ²gt|| · fps², m/s², over (frame, joint) with all three frames
        found (NaN if there are none).
    n_frames : T; fps : frames per second used for the acceleration.
    """

    mpjpe: float
    per_joint_mpjpe: np.ndarray
    per_joint_completeness: np.ndarray
    pck_5cm: float
    pck_10cm: float
    completeness: float
    swap_rate_arms: float
    swap_rate_legs: float
    accel_error: float
    n_frames: int
    fps: float

    def to_dict(self) -> dict[str, object]:
        """A JSON-ready dict; per-joint arrays become {joint_name: value} (None for NaN)."""
        out: dict[str, object] = {}
        for key, value in asdict(self).items():
            if isinstance(value, np.ndarray):
                pairs = zip(JOINT_NAMES, value, strict=True)
                out[key] = {name: _json_float(v) for name, v in pairs}
            elif isinstance(value, float):
                out[key] = _json_float(value)
            else:
                out[key] = value
        return out


def _json_float(value: float) -> float | None:
    value = float(value)
    return None if np.isnan(value) else value


def _check(pred: np.ndarray, gt: np.ndarray, fps: float) -> None:
    if pred.ndim != 3 or pred.shape[1:] != (N_JOINTS, 3):
        raise MetricsInputError(f"pred must be (T, {N_JOINTS}, 3), got {pred.shape}")
    if gt.shape != pred.shape:
        raise MetricsInputError(
            f"gt {gt.shape} and pred {pred.shape} differ: resample or crop them to the same frames"
        )
    if not fps > 0:
        raise MetricsInputError(f"fps must be positive, got {fps}")


def _limb_distance(pred_limb: np.ndarray, gt_limb: np.ndarray) -> np.ndarray:
    """mean distance over found joints : (T,) for limbs (T, 4, 3); NaN where none is found."""
    dist = np.linalg.norm(pred_limb - gt_limb, axis=-1)
    found = np.isfinite(dist)
    count = found.sum(axis=1)
    total = np.where(found, dist, 0.0).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def limb_swap_frames(
    pred: np.ndarray, gt: np.ndarray, left: tuple[int, ...], right: tuple[int, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame left/right confusion of one limb pair.

    pred, gt : (T, 20, 3) float. Returns (swapped, evaluable), both (T,) bool: a frame is
    swapped when pred's left limb is closer to gt's right limb than to gt's left one, or the
    other way round; evaluable when at least one of pred's two limbs has a found joint.
    """
    left_idx, right_idx = list(left), list(right)
    pl, pr = pred[:, left_idx], pred[:, right_idx]
    gl, gr = gt[:, left_idx], gt[:, right_idx]
    left_own, left_other = _limb_distance(pl, gl), _limb_distance(pl, gr)
    right_own, right_other = _limb_distance(pr, gr), _limb_distance(pr, gl)
    with np.errstate(invalid="ignore"):
        swapped = (left_other < left_own) | (right_other < right_own)
    evaluable = np.isfinite(left_own) | np.isfinite(right_own)
    return swapped & evaluable, evaluable


def evaluate(pred: np.ndarray, gt: np.ndarray, fps: float) -> EvalReport:
    """Compare pred : (T, 20, 3) float (NaN allowed) with gt : (T, 20, 3) float at ``fps``."""
    pred = np.asarray(pred, dtype=float)
    gt = np.asarray(gt, dtype=float)
    _check(pred, gt, fps)
    gt_valid = np.all(np.isfinite(gt), axis=-1)
    found = np.all(np.isfinite(pred), axis=-1) & gt_valid
    error = np.where(found, np.linalg.norm(np.where(found[..., None], pred - gt, 0.0), axis=-1), 0)
    n_valid = int(gt_valid.sum())
    n_found = int(found.sum())

    per_joint_found = found.sum(axis=0)
    per_joint_valid = gt_valid.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_joint_mpjpe = np.where(
            per_joint_found > 0, error.sum(axis=0) / np.maximum(per_joint_found, 1), np.nan
        )
        per_joint_completeness = np.where(
            per_joint_valid > 0, per_joint_found / np.maximum(per_joint_valid, 1), np.nan
        )

    def fraction(count: float, total: int) -> float:
        return count / total if total > 0 else float("nan")

    swap_rates = []
    for left, right in ((LEFT_ARM, RIGHT_ARM), (LEFT_LEG, RIGHT_LEG)):
        swapped, evaluable = limb_swap_frames(pred, gt, left, right)
        swap_rates.append(fraction(int(swapped.sum()), int(evaluable.sum())))

    accel_error = float("nan")
    if pred.shape[0] >= 3:
        acc_pred = (pred[2:] - 2 * pred[1:-1] + pred[:-2]) * fps**2
        acc_gt = (gt[2:] - 2 * gt[1:-1] + gt[:-2]) * fps**2
        ok = found[2:] & found[1:-1] & found[:-2]
        if ok.any():
            accel_error = float(np.linalg.norm(acc_pred[ok] - acc_gt[ok], axis=-1).mean())

    return EvalReport(
        mpjpe=fraction(float(error.sum()), n_found),
        per_joint_mpjpe=per_joint_mpjpe,
        per_joint_completeness=per_joint_completeness,
        pck_5cm=fraction(int((found & (error <= 0.05)).sum()), n_valid),
        pck_10cm=fraction(int((found & (error <= 0.10)).sum()), n_valid),
        completeness=fraction(n_found, n_valid),
        swap_rate_arms=swap_rates[0],
        swap_rate_legs=swap_rates[1],
        accel_error=accel_error,
        n_frames=int(pred.shape[0]),
        fps=float(fps),
    )


def format_table(report: EvalReport) -> str:
    """A plain-text table: one row per joint (MPJPE in cm, found %), then the sequence figures."""

    def cm(value: float) -> str:
        return "   n/a" if np.isnan(value) else f"{100 * value:6.2f}"

    def pct(value: float) -> str:
        return "   n/a" if np.isnan(value) else f"{100 * value:5.1f}%"

    width = max(len(name) for name in JOINT_NAMES)
    lines = [f"{'joint':<{width}}  MPJPE cm   found", "-" * (width + 19)]
    for name, err, comp in zip(
        JOINT_NAMES, report.per_joint_mpjpe, report.per_joint_completeness, strict=True
    ):
        lines.append(f"{name:<{width}}  {cm(float(err))}    {pct(float(comp))}")
    lines.append("-" * (width + 19))
    accel = "n/a" if np.isnan(report.accel_error) else f"{report.accel_error:.3f} m/s²"
    lines += [
        f"{'MPJPE':<{width}}  {cm(report.mpjpe)} cm",
        f"{'PCK@5cm':<{width}}  {pct(report.pck_5cm)}",
        f"{'PCK@10cm':<{width}}  {pct(report.pck_10cm)}",
        f"{'completeness':<{width}}  {pct(report.completeness)}",
        f"{'swap rate arms':<{width}}  {pct(report.swap_rate_arms)}",
        f"{'swap rate legs':<{width}}  {pct(report.swap_rate_legs)}",
        f"{'accel error':<{width}}  {accel}",
        f"{'frames':<{width}}  {report.n_frames} at {report.fps:g} fps",
    ]
    return "\n".join(lines)

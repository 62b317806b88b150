"""The STC spatial-temporal adjustment: the L0 model of STC_METHOD.md §3, solved exactly as stated.

Per coordinate k, with X (T, 20) the trajectories and D the second-difference matrix (rows 1
and T zero)::

    min_X  ||D X||_0  +  α Σ_j Σ_t w_tj (X_tj − z_tj)²,
    z_j = x_j + β_j ε (x_parent(j) − x_j)      (root: z = x)

solved by half-quadratic splitting with Y ≈ D X: the Y-step hard-thresholds D X at 1/λ (each
coordinate, or each joint's 3-vector when ``group_sparse``), the X-step solves the pentadiagonal
system (α W + λ DᵀD) X = α W Z + λ Dᵀ Y with one banded Cholesky per distinct weight column
(a single one for per-frame weights) for all right-hand sides: O(T) per step. λ grows from
``lambda_init·α`` by ``kappa`` up to ``lambda_max·α`` (Xu et al. 2011).

Missing data: a joint with weight 0 or a NaN coordinate in a frame has no data term there, and the
model fills it (piecewise linearly, as D X = 0 costs nothing). A vanishing ridge (1e-9 α) towards
the linear interpolation of the observed targets keeps the system definite where nothing else
determines X (T ≤ 2, or a single observed frame). A joint never observed stays NaN.

Units: metres, so ``alpha`` is in 1/m²: a break in a trajectory is kept when it lowers the
weighted squared residual by more than 1/α (α = 2500 ↔ (2 cm)²).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solveh_banded

from stc_service.skeleton.joints import N_JOINTS, PARENTS, Joint

ROBUST_WARMUP_ROUNDS = 3
"""Reweighting rounds on the smooth (Y = 0, λ = lambda_init·α) solution before the continuation."""


class SkeletonArrayError(ValueError):
    """An input array does not have the documented shape (joints (T, 20, 3), weights ...)."""


def _paper_beta() -> tuple[float, ...]:
    pushed_away = {
        Joint.WRIST_LEFT,
        Joint.HAND_LEFT,
        Joint.WRIST_RIGHT,
        Joint.HAND_RIGHT,
        Joint.ANKLE_LEFT,
        Joint.FOOT_LEFT,
        Joint.ANKLE_RIGHT,
        Joint.FOOT_RIGHT,
    }
    return tuple(-1.0 if j in pushed_away else 1.0 for j in Joint)


PAPER_BETA: tuple[float, ...] = _paper_beta()
"""beta : (20,), +1 (pull towards the parent) except −1 (push away) for the last two joints of
each limb: wrist, hand, ankle, foot. The root's entry is unused."""


@dataclass(frozen=True)
class L0Params:
    """Parameters of the L0 model and its solver.

    alpha : data-term weight, 1/m², > 0.
    epsilon : size of the parent term, in [0, 1); 0 disables it.
    beta : (20,) direction of the parent term per joint (see ``PAPER_BETA``).
    group_sparse : count a joint's break once (threshold the norm of its 3-vector of D X)
        instead of once per coordinate.
    robust : reweight the data term with Tukey's biweight of the residual ||X − Z||, first on
        a smooth start (``ROBUST_WARMUP_ROUNDS`` solves with Y = 0), then at every continuation
        step, so outlier frames lose their pull. The residual scale is
        max(1.4826·median residual, ``robust_min_scale``) and the cut-off ``robust_c`` times it.
    constant_bone_lengths : after the solve, set every bone to its median length over the
        sequence, parent to child (the child keeps its direction from the parent).
    lambda_init, kappa, lambda_max : continuation λ = lambda_init·α, ·kappa per step, while
        λ ≤ lambda_max·α.
    refit : after the continuation, re-solve the data term exactly on the support the last
        Y-step kept (D X free at its breaks, pinned to 0 elsewhere). This can only lower the
        model's objective; it removes the rounding HQS leaves at a break (on a clean
        piecewise-linear line with α = 1/(5 cm)² the mean error drops from 16 mm to 0.1 mm).
    """

    alpha: float = 2500.0
    epsilon: float = 0.0
    beta: tuple[float, ...] = field(default=PAPER_BETA)
    group_sparse: bool = False
    robust: bool = False
    robust_c: float = 4.685
    robust_min_scale: float = 0.01
    constant_bone_lengths: bool = False
    lambda_init: float = 2.0
    kappa: float = 2.0
    lambda_max: float = 1e5
    refit: bool = True

    def __post_init__(self) -> None:
        if not self.alpha > 0:
            raise ValueError(f"alpha must be > 0 (1/m²), got {self.alpha}")
        if not 0 <= self.epsilon < 1:
            raise ValueError(f"epsilon must be in [0, 1), got {self.epsilon}")
        if len(self.beta) != N_JOINTS:
            raise ValueError(f"beta needs one entry per joint ({N_JOINTS}), got {len(self.beta)}")
        if not self.kappa > 1:
            raise ValueError(f"kappa must be > 1 for the continuation to end, got {self.kappa}")
        if not 0 < self.lambda_init <= self.lambda_max:
            raise ValueError("need 0 < lambda_init <= lambda_max")
        if not (self.robust_c > 0 and self.robust_min_scale > 0):
            raise ValueError("robust_c and robust_min_scale must be > 0")


@dataclass(frozen=True)
class L0Result:
    """Solution of the L0 model.

    joints : (T, 20, 3) float, NaN only for joints never observed.
    breaks : (T, 20) bool, where the last Y-step kept D X (a trajectory kink) for the joint.
    weights : (T, 20) float, the data weights used at the end (robust reweighting included).
    n_steps : number of continuation steps run.
    """

    joints: np.ndarray
    breaks: np.ndarray
    weights: np.ndarray
    n_steps: int


def check_joints(joints: np.ndarray, name: str = "joints") -> np.ndarray:
    """joints as a float array, checked to be (T, 20, 3) with T ≥ 1."""
    array = np.asarray(joints, dtype=float)
    if array.ndim != 3 or array.shape[1:] != (N_JOINTS, 3) or array.shape[0] < 1:
        raise SkeletonArrayError(
            f"{name} must be (T, {N_JOINTS}, 3) with T >= 1 in world metres, got {array.shape}"
        )
    return array


def frame_joint_weights(
    weights: np.ndarray | None, n_frames: int, name: str = "weights"
) -> np.ndarray:
    """weights (T,) or (T, 20) (None = all ones) as a (T, 20) float array, checked ≥ 0."""
    if weights is None:
        return np.ones((n_frames, N_JOINTS))
    array = np.asarray(weights, dtype=float)
    if array.shape == (n_frames,):
        array = np.repeat(array[:, None], N_JOINTS, axis=1)
    if array.shape != (n_frames, N_JOINTS):
        raise SkeletonArrayError(
            f"{name} must be ({n_frames},) per frame or ({n_frames}, {N_JOINTS}) per joint, "
            f"got {array.shape}"
        )
    if not np.all(np.isfinite(array)) or np.any(array < 0):
        raise SkeletonArrayError(f"{name} must be finite and >= 0 (0 marks missing data)")
    return array


def second_difference(x: np.ndarray) -> np.ndarray:
    """D x along axis 0 for x : (T, ...): row t is x[t−1] − 2x[t] + x[t+1], rows 0 and T−1 zero."""
    out = np.zeros_like(x)
    if x.shape[0] >= 3:
        out[1:-1] = x[:-2] - 2 * x[1:-1] + x[2:]
    return out


def _second_difference_transpose(y: np.ndarray) -> np.ndarray:
    """Dᵀ y along axis 0 for y : (T, ...) (rows 0 and T−1 of y are ignored, as D's are zero)."""
    out = np.zeros_like(y)
    if y.shape[0] >= 3:
        inner = y[1:-1]
        out[:-2] += inner
        out[1:-1] -= 2 * inner
        out[2:] += inner
    return out


def penalised_normal_bands(data_weight: np.ndarray, row_penalty: np.ndarray) -> np.ndarray:
    """Upper banded form (3, T) of diag(data_weight) + Dᵀ diag(row_penalty) D.

    data_weight, row_penalty : (T,) float ≥ 0 (row_penalty[0] and [T−1] are ignored).
    The layout is the one ``scipy.linalg.solveh_banded`` takes with two super-diagonals.
    """
    n = data_weight.shape[0]
    bands = np.zeros((3, n))
    bands[2] = data_weight
    if n >= 3:
        mu = row_penalty[1:-1]
        bands[2, :-2] += mu
        bands[2, 1:-1] += 4 * mu
        bands[2, 2:] += mu
        bands[1, 1:-1] -= 2 * mu  # A[r-1, r]
        bands[1, 2:] -= 2 * mu  # A[r, r+1]
        bands[0, 2:] += mu  # A[r-1, r+1]
    return bands


def solve_penalised(
    data_weight: np.ndarray, row_penalty: np.ndarray, rhs: np.ndarray
) -> np.ndarray:
    """Solve (diag(data_weight) + Dᵀ diag(row_penalty) D) x = rhs for rhs : (T, m), in O(T m).

    The matrix must be positive definite (data_weight > 0 where D does not pin x down).
    """
    bands = penalised_normal_bands(data_weight, row_penalty)
    if rhs.shape[0] == 1:
        return np.asarray(rhs / bands[2, 0])
    return np.asarray(solveh_banded(bands, rhs, lower=False, check_finite=False))


def data_target(joints: np.ndarray, epsilon: float, beta: tuple[float, ...]) -> np.ndarray:
    """z : (T, 20, 3), z_j = x_j + β_j ε (x_parent − x_j); the root, and joints whose parent is
    missing in that frame, keep z = x."""
    target = joints.copy()
    if epsilon == 0:
        return target
    children = np.arange(1, N_JOINTS)
    pull = np.asarray(beta, dtype=float)[children, None] * epsilon
    delta = joints[:, PARENTS[children]] - joints[:, children]
    parent_ok = np.all(np.isfinite(joints[:, PARENTS[children]]), axis=-1, keepdims=True)
    target[:, children] += np.where(parent_ok, pull * np.where(parent_ok, delta, 0.0), 0.0)
    return target


def interpolate_gaps(values: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """Linear interpolation in time of each joint over its unobserved frames.

    values : (T, 20, 3) float; observed : (T, 20) bool. Before the first and after the last
    observed frame the nearest observation is held; a joint never observed stays NaN.
    """
    out = np.full_like(values, np.nan)
    frames = np.arange(values.shape[0])
    for j in range(values.shape[1]):
        seen = observed[:, j]
        if not seen.any():
            continue
        for k in range(3):
            out[:, j, k] = np.interp(frames, frames[seen], values[seen, j, k])
    return out


def median_bone_lengths(joints: np.ndarray) -> np.ndarray:
    """lengths : (20,) float, median over frames of each joint's distance to its parent
    (root 0; NaN frames ignored, NaN if a bone is never seen)."""
    lengths = np.zeros(N_JOINTS)
    children = np.arange(1, N_JOINTS)
    dist = np.linalg.norm(joints[:, children] - joints[:, PARENTS[children]], axis=-1)
    seen = np.isfinite(dist).any(axis=0)
    lengths[children[~seen]] = np.nan
    if seen.any():
        lengths[children[seen]] = np.nanmedian(dist[:, seen], axis=0)
    return lengths


def project_bone_lengths(joints: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Set every bone to ``lengths`` (20,), parent to child: child = parent + L · unit(bone).

    joints : (T, 20, 3) float. A zero-length or NaN bone, or a NaN length, is left as it is.
    Relies on the joint table's order (a parent's index is below its children's).
    """
    out = joints.copy()
    for j in range(1, N_JOINTS):
        p = PARENTS[j]
        bone = joints[:, j] - joints[:, p]
        norm = np.linalg.norm(bone, axis=-1, keepdims=True)
        ok = (norm > 1e-9) & np.isfinite(norm) & np.isfinite(lengths[j])
        unit = np.where(ok, bone / np.where(ok, norm, 1.0), 0.0)
        out[:, j] = np.where(ok, out[:, p] + lengths[j] * unit, out[:, p] + bone)
    return out


def _tukey_weights(residual: np.ndarray, active: np.ndarray, params: L0Params) -> np.ndarray:
    """Biweight (T, 20) of residual norms (T, 20) over the active (data-carrying) entries."""
    if not active.any():
        return np.ones_like(residual)
    scale = max(1.4826 * float(np.median(residual[active])), params.robust_min_scale)
    u = residual / (params.robust_c * scale)
    return np.where(u < 1, (1 - u**2) ** 2, 0.0)


def _x_step(
    data_weight: np.ndarray, rhs_data: np.ndarray, dty: np.ndarray, lam: float
) -> np.ndarray:
    """Solve (diag(data_weight_j) + λ DᵀD) x_j = rhs_data_j + λ (DᵀY)_j for every joint j.

    data_weight : (T, J); rhs_data, dty : (T, J, 3). Joints sharing a weight column share one
    factorisation (one for all when the weights are per frame).
    """
    n_frames, n_joints = data_weight.shape
    out = np.empty_like(rhs_data)
    penalty = np.full(n_frames, lam)
    columns, group_of = np.unique(data_weight, axis=1, return_inverse=True)
    group_of = group_of.reshape(-1)
    for g in range(columns.shape[1]):
        members = np.flatnonzero(group_of == g)
        rhs = (rhs_data[:, members] + lam * dty[:, members]).reshape(n_frames, -1)
        out[:, members] = solve_penalised(columns[:, g], penalty, rhs).reshape(
            n_frames, members.size, 3
        )
    return out


def _refit_on_support(
    data_weight: np.ndarray, rhs_data: np.ndarray, keep: np.ndarray, lam: float
) -> np.ndarray:
    """Minimise the weighted data term with D x pinned (penalty ``lam``) off the kept rows.

    data_weight : (T, J); rhs_data : (T, J, 3); keep : (T, J, 3) bool. One banded solve per
    trajectory (their supports differ): O(T) each.
    """
    out = np.empty_like(rhs_data)
    for j in range(rhs_data.shape[1]):
        for k in range(3):
            penalty = np.where(keep[:, j, k], 0.0, lam)
            out[:, j, k] = solve_penalised(data_weight[:, j], penalty, rhs_data[:, j, k : k + 1])[
                :, 0
            ]
    return out


def l0_solve(
    joints: np.ndarray, params: L0Params | None = None, weights: np.ndarray | None = None
) -> L0Result:
    """Run the L0 model on joints : (T, 20, 3) (NaN where missing) with optional data weights
    (T,) or (T, 20) (0 = missing, to be filled). See the module docstring."""
    params = params or L0Params()
    x_init = check_joints(joints)
    n_frames = x_init.shape[0]
    base_weight = frame_joint_weights(weights, n_frames)
    finite = np.all(np.isfinite(x_init), axis=-1)
    base_weight = np.where(finite, base_weight, 0.0)
    observed = base_weight > 0

    target = data_target(np.where(finite[..., None], x_init, np.nan), params.epsilon, params.beta)
    target_filled = interpolate_gaps(target, observed)
    solvable = observed.any(axis=0)
    target_filled[:, ~solvable] = 0.0
    target = np.where(observed[..., None], target, 0.0)

    alpha = params.alpha
    ridge = 1e-9 * alpha
    weight = base_weight.copy()

    def data_side(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        lhs = alpha * w + ridge
        rhs = alpha * w[..., None] * target + ridge * target_filled
        return lhs, rhs

    x = target_filled.copy()
    breaks = np.zeros((n_frames, N_JOINTS), dtype=bool)
    n_steps = 0
    if n_frames >= 3:
        lam = params.lambda_init * alpha
        if params.robust:
            # Reweight on a smooth start first: the first Y-step would otherwise keep an
            # outlier frame as a (cheap) spike, and its residual would never look large.
            for _ in range(ROBUST_WARMUP_ROUNDS):
                lhs, rhs = data_side(weight)
                x = _x_step(lhs, rhs, np.zeros_like(x), lam)
                residual = np.where(observed, np.linalg.norm(x - target, axis=-1), 0.0)
                weight = base_weight * _tukey_weights(residual, observed, params)
        while lam <= params.lambda_max * alpha:
            dx = second_difference(x)
            if params.group_sparse:
                keep = np.sum(dx**2, axis=-1, keepdims=True) > 1.0 / lam
                keep = np.broadcast_to(keep, dx.shape)
            else:
                keep = dx**2 > 1.0 / lam
            y = np.where(keep, dx, 0.0)
            lhs, rhs = data_side(weight)
            x = _x_step(lhs, rhs, _second_difference_transpose(y), lam)
            if params.robust:
                residual = np.where(observed, np.linalg.norm(x - target, axis=-1), 0.0)
                weight = base_weight * _tukey_weights(residual, observed, params)
            breaks = np.any(keep, axis=-1)
            lam *= params.kappa
            n_steps += 1
        if params.refit:
            lhs, rhs = data_side(weight)
            x = _refit_on_support(lhs, rhs, keep, lam / params.kappa)
    else:
        lhs, rhs = data_side(weight)
        x = rhs / lhs[..., None]

    if params.constant_bone_lengths:
        x = project_bone_lengths(x, median_bone_lengths(x))
    x[:, ~solvable] = np.nan
    return L0Result(joints=x, breaks=breaks & solvable, weights=weight, n_steps=n_steps)


def l0_adjust(
    joints: np.ndarray, params: L0Params | None = None, weights: np.ndarray | None = None
) -> np.ndarray:
    """Adjusted joints : (T, 20, 3) from the L0 model; see ``l0_solve``."""
    return l0_solve(joints, params, weights).joints

"""The STC spatial-temporal adjustment: the L0 model of STC_METHOD.md §3, as stated.

Per coordinate k, with X (T, 20) the trajectories and D the second-difference matrix (rows 1
and T zero)::

    min_X  ||D X||_0  +  α Σ_j Σ_t w_tj (X_tj − z_tj)²,
    z_j = x_j + β_j ε (x_parent(j) − x_j)      (root: z = x)

solved by half-quadratic splitting with Y ≈ D X: the Y-step hard-thresholds D X at 1/λ (each
coordinate, or each joint's 3-vector when ``group_sparse``), the X-step solves the pentadiagonal
system (α W + λ DᵀD) X = α W Z + λ Dᵀ Y with one banded Cholesky per distinct weight column
(a single one for per-frame weights) for all right-hand sides: O(T) per step. λ grows from
``lambda_init·α`` by ``kappa`` up to ``lambda_max·α`` (Xu et al. 2011).

HQS is a heuristic: it rounds each kink over two or three frames, commits early to breaks in
noise and never revisits them. Two optional polishing steps (``refit``, ``prune``; on by
default, off in the paper's form) descend on the exact objective from HQS's support: the
exact least-squares fit on that support, then greedy removal of breaks not worth their cost and
merging of close pairs. Measured on noisy piecewise-linear trajectories (3 mm noise, kinks of
3-6 cm/frame, group-sparse, α = 1/(4 cm)²): every break found within ±1 frame in 200 of 200
trajectories, error 0.2× the noise. Per coordinate (not group-sparse), HQS misses kinks that
are small in one axis, and the polish cannot add breaks back.

Short sequences (T < 4, where D has at most one non-zero row) get the data-term solution.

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

MIN_FRAMES = 4
"""Below this many frames D has at most one non-zero row: the data-term solution is returned."""

POLISH_ROUNDS = 3
"""Rounds of (knot removal, close-pair merging) in the prune step."""

MERGE_GAP = 2
"""Interior knots at most this many frames apart are candidates for merging into one."""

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
        Y-step kept (each trajectory a continuous piecewise-linear least-squares fit with its
        breaks as knots). This can only lower the model's objective; it removes the rounding
        HQS leaves at a break (on a clean piecewise-linear line with α = 1/(5 cm)² the mean
        error drops from 16 mm to < 0.01 mm).
    prune : with ``refit``, then remove breaks greedily while the exact objective drops (a
        break is worth 1, its removal costs α × the residual it saved): HQS leaves clusters of
        two or three breaks at one kink and spurious ones in noise.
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
    prune: bool = True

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


def weight_groups(data_weight: np.ndarray) -> list[np.ndarray]:
    """Joint indices grouped by identical weight columns of data_weight : (T, J).

    One group (every joint) for per-frame weights; each group needs one factorisation.
    """
    groups: list[list[int]] = []
    for j in range(data_weight.shape[1]):
        for members in groups:
            if np.array_equal(data_weight[:, members[0]], data_weight[:, j]):
                members.append(j)
                break
        else:
            groups.append([j])
    return [np.array(members) for members in groups]


def _x_step(
    data_weight: np.ndarray,
    rhs_data: np.ndarray,
    dty: np.ndarray,
    lam: float,
    groups: list[np.ndarray],
) -> np.ndarray:
    """Solve (diag(data_weight_j) + λ DᵀD) x_j = rhs_data_j + λ (DᵀY)_j for every joint j.

    data_weight : (T, J); rhs_data, dty : (T, J, 3); groups from ``weight_groups``: joints
    sharing a weight column share one factorisation for all their right-hand sides.
    """
    n_frames = data_weight.shape[0]
    out = np.empty_like(rhs_data)
    penalty = np.full(n_frames, lam)
    for members in groups:
        rhs = (rhs_data[:, members] + lam * dty[:, members]).reshape(n_frames, -1)
        solved = solve_penalised(data_weight[:, members[0]], penalty, rhs)
        out[:, members] = solved.reshape(n_frames, members.size, 3)
    return out


# ---------------------------------------------------------------------------------------------
# Exact polish on a support: continuous piecewise-linear fits with given knots


def _hat_fit(
    weight: np.ndarray, target: np.ndarray, knots: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Weighted least-squares continuous piecewise-linear fit with ``knots``.

    weight : (T,) > 0; target : (T, m); knots : (K,) sorted frames, first 0, last T−1.
    Returns the fit (T, m), the knot values beta (K, m) and the tridiagonal normal matrix
    (diagonal (K,), off-diagonal (K−1,)). Frames between two knots lie on a straight line, so
    D x is zero everywhere except at the interior knots.
    """
    n_frames, n_cols = target.shape
    n_knots = knots.size
    frames = np.arange(n_frames)
    segment = np.clip(np.searchsorted(knots, frames, side="right") - 1, 0, n_knots - 2)
    left, right = knots[segment], knots[segment + 1]
    u = (frames - left) / (right - left)
    a, b = weight * (1 - u), weight * u
    diag = np.bincount(segment, a * (1 - u), n_knots) + np.bincount(segment + 1, b * u, n_knots)
    off = np.bincount(segment, a * u, n_knots - 1)[: n_knots - 1]
    rhs = np.empty((n_knots, n_cols))
    for col in range(n_cols):
        rhs[:, col] = np.bincount(segment, a * target[:, col], n_knots) + np.bincount(
            segment + 1, b * target[:, col], n_knots
        )
    bands = np.vstack([np.concatenate([[0.0], off]), diag])
    beta = np.asarray(solveh_banded(bands, rhs, lower=False, check_finite=False))
    fit = beta[segment] * (1 - u)[:, None] + beta[segment + 1] * u[:, None]
    return fit, beta, diag, off


def _knot_removal_costs(
    beta: np.ndarray, diag: np.ndarray, off: np.ndarray, knots: np.ndarray
) -> np.ndarray:
    """Exact increase of the weighted residual when each interior knot is removed : (K−2,).

    Removing knot i imposes c·beta = 0 (beta_i on the line through its neighbours); the least
    squares residual then grows by (c·beta)² / (c·G⁻¹c), summed over the columns. The needed
    band of G⁻¹ comes from G's LDLᵀ factors by the backward (Takahashi) recursion: O(K).
    """
    n_knots = knots.size
    diag_l, off_l = diag.tolist(), off.tolist()
    d = [0.0] * n_knots
    ell = [0.0] * (n_knots - 1)
    d[0] = diag_l[0]
    for i in range(n_knots - 1):
        ell[i] = off_l[i] / d[i]
        d[i + 1] = diag_l[i + 1] - ell[i] * off_l[i]
    z0 = [0.0] * n_knots  # (G⁻¹)_{i,i}
    z1 = [0.0] * (n_knots - 1)  # (G⁻¹)_{i,i+1}
    z2 = [0.0] * max(n_knots - 2, 0)  # (G⁻¹)_{i,i+2}
    z0[-1] = 1.0 / d[-1]
    for i in range(n_knots - 2, -1, -1):
        z1[i] = -ell[i] * z0[i + 1]
        if i < n_knots - 2:
            z2[i] = -ell[i] * z1[i + 1]
        z0[i] = 1.0 / d[i] - ell[i] * z1[i]
    g0, g1, g2 = np.array(z0), np.array(z1), np.array(z2)
    idx = np.arange(1, n_knots - 1)
    h_left = (knots[idx] - knots[idx - 1]).astype(float)
    h_right = (knots[idx + 1] - knots[idx]).astype(float)
    c_prev, c_next = -h_right / (h_left + h_right), -h_left / (h_left + h_right)
    violation = c_prev[:, None] * beta[idx - 1] + beta[idx] + c_next[:, None] * beta[idx + 1]
    variance = (
        c_prev**2 * g0[idx - 1]
        + g0[idx]
        + c_next**2 * g0[idx + 1]
        + 2 * c_prev * g1[idx - 1]
        + 2 * c_next * g1[idx]
        + 2 * c_prev * c_next * g2[idx - 1]
    )
    return np.asarray(np.sum(violation**2, axis=1) / variance)


def _merge_close_knots(
    weight: np.ndarray, target: np.ndarray, knots: np.ndarray, fit: np.ndarray, beta: np.ndarray
) -> np.ndarray:
    """Replace pairs of interior knots at most ``MERGE_GAP`` frames apart by one knot where that
    lowers the objective, judged with the surrounding knots held: a valid descent step (HQS
    and the removal step can leave a kink as two breaks astride it). Returns the new knots."""
    out = list(knots.tolist())
    i = 1
    n_knots = knots.size
    drop: set[int] = set()
    replace_at: dict[int, int] = {}
    while i < n_knots - 2:
        if knots[i + 1] - knots[i] > MERGE_GAP:
            i += 1
            continue
        start, stop = int(knots[i - 1]), int(knots[i + 2])
        frames = np.arange(start, stop + 1)
        w = weight[frames][:, None]
        z = target[frames]
        current = float(np.sum(w * (fit[frames] - z) ** 2)) + 2.0
        best, best_at = current, -1
        for m in range(int(knots[i]), int(knots[i + 1]) + 1):
            hat = np.where(
                frames <= m,
                (frames - start) / max(m - start, 1),
                (stop - frames) / max(stop - m, 1),
            )
            fixed = np.where(
                (frames <= m)[:, None],
                beta[i - 1] * (1 - hat)[:, None],
                beta[i + 2] * (1 - hat)[:, None],
            )
            value = np.sum(w * hat[:, None] * (z - fixed), axis=0) / max(
                float(np.sum(w[:, 0] * hat**2)), 1e-300
            )
            cost = float(np.sum(w * (fixed + hat[:, None] * value - z) ** 2)) + 1.0
            if cost < best - 1e-12:
                best, best_at = cost, m
        if best_at >= 0:
            replace_at[i] = best_at
            drop.add(i + 1)
            i += 3  # the window's knots are settled for this round
        else:
            i += 1
    for index, frame in replace_at.items():
        out[index] = frame
    return np.array([k for index, k in enumerate(out) if index not in drop], dtype=np.int64)


def _objective(weight: np.ndarray, target: np.ndarray, fit: np.ndarray, knots: np.ndarray) -> float:
    """Breaks (interior knots, 1 each) + weighted squared residual of a fit."""
    return knots.size - 2 + float(np.sum(weight[:, None] * (fit - target) ** 2))


def _remove_knots(
    weight: np.ndarray, target: np.ndarray, knots: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Greedy removal of knots whose exact removal cost is below 1, several non-adjacent ones
    per round, while the objective drops. Returns (knots, fit, beta)."""
    fit, beta, diag, off = _hat_fit(weight, target, knots)
    objective = _objective(weight, target, fit, knots)
    while knots.size > 2:
        costs = _knot_removal_costs(beta, diag, off, knots)
        order = np.argsort(costs)
        order = order[costs[order] < 1.0] + 1  # knot indices, cheapest first
        if order.size == 0:
            break
        chosen: list[int] = []
        taken = np.zeros(knots.size, dtype=bool)
        for k in order:  # neighbours interact: at most one of each pair per round
            if not (taken[k - 1] or taken[k + 1]):
                chosen.append(int(k))
                taken[k] = True
        for attempt in (chosen, chosen[:1]):
            trial = np.delete(knots, attempt)
            trial_fit, trial_beta, trial_diag, trial_off = _hat_fit(weight, target, trial)
            trial_objective = _objective(weight, target, trial_fit, trial)
            if trial_objective < objective:
                break
        if trial_objective >= objective:
            break
        knots, fit, beta, diag, off = trial, trial_fit, trial_beta, trial_diag, trial_off
        objective = trial_objective
    return knots, fit, beta


def _prune_support(
    weight: np.ndarray, target: np.ndarray, rows: np.ndarray, prune: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Exact refit on the break ``rows`` (sorted interior frames); with ``prune``, then remove
    breaks that cost more (1 each) than the residual they save and merge close pairs, while
    the objective drops.

    weight : (T,) > 0 (α included); target : (T, m). Returns (fit (T, m), remaining rows).
    """
    n_frames = weight.size
    knots = np.concatenate([[0], rows, [n_frames - 1]]).astype(np.int64)
    if not prune:
        return _hat_fit(weight, target, knots)[0], knots[1:-1]
    for _ in range(POLISH_ROUNDS):
        knots, fit, beta = _remove_knots(weight, target, knots)
        merged = _merge_close_knots(weight, target, knots, fit, beta)
        if merged.size == knots.size:
            break
        knots = merged
        fit = _hat_fit(weight, target, knots)[0]
    return fit, knots[1:-1]


def _polish(
    data_weight: np.ndarray, rhs_data: np.ndarray, keep: np.ndarray, group: bool, prune: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Refit (and prune) every trajectory on the support HQS kept.

    data_weight : (T, J) (α included, > 0); rhs_data : (T, J, 3) = weight · target;
    keep : (T, J, 3) bool. Returns x (T, J, 3) and breaks (T, J) bool.
    """
    n_frames, n_joints = data_weight.shape
    x = np.empty_like(rhs_data)
    breaks = np.zeros((n_frames, n_joints), dtype=bool)
    target = rhs_data / data_weight[..., None]
    for j in range(n_joints):
        columns = [slice(0, 3)] if group else [slice(k, k + 1) for k in range(3)]
        for cols in columns:
            rows = np.flatnonzero(keep[1:-1, j, cols.start]) + 1
            fit, kept_rows = _prune_support(data_weight[:, j], target[:, j, cols], rows, prune)
            x[:, j, cols] = fit
            breaks[kept_rows, j] = True
    return x, breaks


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
    groups: list[np.ndarray] | None = None
    breaks = np.zeros((n_frames, N_JOINTS), dtype=bool)
    n_steps = 0
    if n_frames >= MIN_FRAMES:
        lam = params.lambda_init * alpha
        if params.robust:
            # Reweight on a smooth start first: the first Y-step would otherwise keep an
            # outlier frame as a (cheap) spike, and its residual would never look large.
            for _ in range(ROBUST_WARMUP_ROUNDS):
                lhs, rhs = data_side(weight)
                x = _x_step(lhs, rhs, np.zeros_like(x), lam, weight_groups(lhs))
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
            if groups is None or params.robust:
                groups = weight_groups(lhs)
            x = _x_step(lhs, rhs, _second_difference_transpose(y), lam, groups)
            if params.robust:
                residual = np.where(observed, np.linalg.norm(x - target, axis=-1), 0.0)
                weight = base_weight * _tukey_weights(residual, observed, params)
            breaks = np.any(keep, axis=-1)
            lam *= params.kappa
            n_steps += 1
        if params.refit:
            lhs, rhs = data_side(weight)
            x, breaks = _polish(lhs, rhs, keep, params.group_sparse, params.prune)
    else:
        lhs, rhs = data_side(weight)
        x = rhs / lhs[..., None]

    if params.constant_bone_lengths:
        x = project_bone_lengths(x, median_bone_lengths(x))
    x[:, ~solvable] = np.nan
    return L0Result(joints=x, breaks=breaks & solvable, weights=weight, n_steps=n_steps)


def break_frames(breaks: np.ndarray) -> np.ndarray:
    """Frames of the break events in breaks : (T,) bool, one per run of consecutive breaks
    (its middle frame): HQS often marks a kink on two or three neighbouring frames."""
    padded = np.concatenate([[False], np.asarray(breaks, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    starts, stops = edges[0::2], edges[1::2] - 1
    return ((starts + stops) // 2).astype(np.int64)


def l0_adjust(
    joints: np.ndarray, params: L0Params | None = None, weights: np.ndarray | None = None
) -> np.ndarray:
    """Adjusted joints : (T, 20, 3) from the L0 model; see ``l0_solve``."""
    return l0_solve(joints, params, weights).joints

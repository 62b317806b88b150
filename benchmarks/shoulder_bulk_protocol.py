"""Issue 11, sixth round: ``RingPlacement.shoulder_bulk`` fitted and placed held out.

The shift's three constants (the forearm-radius ratio beyond which an upper arm counts as
bulky, the inward and the forward factor) are fitted, for each protocol cell, on frame 0 of
the cells that share neither its shape nor its motion, and that cell's frames are then placed
with them: the protocol table of this placement is held out like every other one.

Training rows: one per cell, from the ``OWN_ARM_PLACEMENT`` run without the shift (both
shoulders' error in the placed trunk frame) and the frame's upper-arm and forearm ring radii
(``initial.upper_arm_bulk``'s measurements).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from benchmarks import skeleton_protocol as protocol
from stc_service.skeleton import initial as init
from stc_service.skeleton.joints import Joint
from stc_service.skeleton.mesh import MeshRejected, clean_mesh, coarsen_mesh
from stc_service.skeleton.segment import Limb, segment_body

BULK_RATIOS: tuple[float, ...] = (1.7, 1.8, 1.9, 2.0, 2.1)
"""candidate forearm-radius ratios, chosen per fold on its training rows"""

_ARMS = ((Limb.ARM_L, Joint.SHOULDER_LEFT, 1.0), (Limb.ARM_R, Joint.SHOULDER_RIGHT, -1.0))


@dataclass(frozen=True)
class BulkRows:
    """One row per cell (frame 0) with both arms measured.

    shape, motion : (R,) str; upper, forearm : (R, 2) float metres, (left, right) arm's mean raw
    ring radius at ``bulk_levels`` and smallest at ``arm_girth_levels``; error : (R, 2, 2) float
    metres, each (left, right) placed shoulder minus the true one along (outward, forward) of
    the placed trunk frame."""

    shape: np.ndarray
    motion: np.ndarray
    upper: np.ndarray
    forearm: np.ndarray
    error: np.ndarray


def _trunk_frame(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(left, forward, up) unit vectors as ``initial._trunk_axes`` builds them, joints (20, 3)."""
    hl, hr, neck = joints[Joint.HIP_LEFT], joints[Joint.HIP_RIGHT], joints[Joint.SHOULDER_CENTER]
    if not (np.isfinite(hl).all() and np.isfinite(hr).all() and np.isfinite(neck).all()):
        return None
    up = neck - 0.5 * (hl + hr)
    up = up / np.linalg.norm(up)
    left = (hl - hr) - float((hl - hr) @ up) * up
    left = left / np.linalg.norm(left)
    return left, np.cross(left, up), up


def bulk_rows(run: protocol.ProtocolRun, rp: init.RingPlacement) -> BulkRows:
    """Training rows from frame 0 of every cell of ``run`` (placed without the shift)."""
    motions = {m.name: m for m in protocol.available_motions()}
    params = init.SURFACE_PARAMS.segment
    out: dict[str, list] = {k: [] for k in ("shape", "motion", "upper", "forearm", "error")}
    for index in np.unique(run.cell):
        first = int(np.flatnonzero(run.cell == index)[0])
        shape, motion = str(run.shape[first]), str(run.motion[first])
        frame = _trunk_frame(run.joints[first])
        if frame is None:
            continue
        cell = protocol.make_cell(shape, motions[motion], 1, run.fps)
        try:
            working = coarsen_mesh(
                clean_mesh(cell.vertices[0], cell.faces), params.max_graph_vertices
            )
            seg = segment_body(working, params, np.array([0.0, 1.0, 0.0]))
        except MeshRejected:
            continue
        left, forward, up = frame
        arms = []
        for limb, joint, side in _ARMS:
            outward, ahead = side * left, forward
            if rp.bulk_in_arm_frame:
                girth = init.limb_girth(seg, limb, rp.arm_girth_levels, rp)
                line = init._axis_line(seg, limb, rp.upper_arm_axis, rp, girth)
                if line is None:
                    break
                outward, ahead = init.arm_bulk_frame(up, outward, forward, -line[1])
            upper = [seg.ring(limb, level) for level in rp.bulk_levels]
            fore = [seg.ring(limb, level) for level in rp.arm_girth_levels]
            upper_r = [r.radius for r in upper if r is not None]
            fore_r = [r.radius for r in fore if r is not None]
            err = run.joints[first, joint] - run.truth[first, joint]
            if not upper_r or not fore_r or not np.isfinite(err).all():
                break
            arms.append((float(np.mean(upper_r)), min(fore_r), (err @ outward, err @ ahead)))
        if len(arms) < 2:
            continue
        for key, value in (
            ("shape", shape),
            ("motion", motion),
            ("upper", [a[0] for a in arms]),
            ("forearm", [a[1] for a in arms]),
            ("error", [a[2] for a in arms]),
        ):
            out[key].append(value)
    return BulkRows(**{k: np.array(v, dtype=None) for k, v in out.items()})


def fit_shoulder_bulk(
    upper: np.ndarray, forearm: np.ndarray, error: np.ndarray
) -> tuple[float, float, float]:
    """(ratio, inward, forward) for ``RingPlacement.shoulder_bulk``: for each of
    :data:`BULK_RATIOS`, least-squares factors of both shoulders' errors on the body's bulk
    (the smaller arm's, as the placement takes it), held to inward and forward shifts; the
    ratio whose corrected shoulders are nearest their truth on these rows.

    upper, forearm : (R, 2) float metres; error : (R, 2, 2) float metres (see ``BulkRows``)."""
    best: tuple[float, tuple[float, float, float]] | None = None
    errors = error.reshape(-1, 2)
    for ratio in BULK_RATIOS:
        bulk = np.repeat(np.maximum(0.0, upper - ratio * forearm).min(axis=1), 2)
        norm = float(bulk @ bulk)
        if norm <= 0:
            continue
        slope = (bulk @ errors) / norm  # error per metre of bulk: (outward, forward)
        k = np.array([max(0.0, float(slope[0])), min(0.0, float(slope[1]))])
        residual = float(np.linalg.norm(errors - np.outer(bulk, k), axis=1).mean())
        if best is None or residual < best[0]:
            best = (residual, (ratio, float(k[0]), -float(k[1])))
    return (BULK_RATIOS[-1], 0.0, 0.0) if best is None else best[1]


def fit_all_rows(rows: BulkRows) -> tuple[float, float, float]:
    """``fit_shoulder_bulk`` on every row, rounded as ``SHOULDER_BULK`` is written."""
    ratio, inward, forward = fit_shoulder_bulk(rows.upper, rows.forearm, rows.error)
    return ratio, round(inward, 2), round(forward, 2)


def calibrate_root_weight(level: float, across: bool = False) -> float:
    """``RingPlacement.shoulder_root``'s weight on the 48 calibration frames of the four
    ``BODY_SHAPES`` (none a protocol body): least squares of the ring line's shoulders' outward
    error (trunk frame, no bulk shift) on the root ring's outward offset from them; ``across``:
    along the outward direction's part across the upper-arm line
    (its length the sine of the angle: the pull fades as the arm turns sideways; issue 11's
    ninth round, not a placement option: it calibrates to no pull)."""
    from benchmarks.bench_skeleton import frames  # the calibration frames live there
    from drivers.sim.body import BODY_SHAPES

    rp = dataclasses.replace(init.OWN_ARM_PLACEMENT, shoulder_bulk=None)
    params = init.InitialParams(rings=rp, correction=None)
    offsets, errors, lengths = [], [], []
    for _, vertices, faces, truth in frames(list(BODY_SHAPES)):
        working = coarsen_mesh(clean_mesh(vertices, faces), params.segment.max_graph_vertices)
        seg = segment_body(working, params.segment, np.array([0.0, 1.0, 0.0]))
        joints = init._place_rings(seg, params).joints
        frame = _trunk_frame(joints)
        if frame is None:
            continue
        for limb, joint, side in _ARMS:
            girth = init.limb_girth(seg, limb, rp.arm_girth_levels, rp)
            root, _ = init.limb_tube_ring(seg, limb, level, rp, girth)
            line = init._axis_line(seg, limb, rp.upper_arm_axis, rp, girth)
            if root is None or line is None or not np.isfinite(joints[joint]).all():
                continue
            pull = side * frame[0]
            if across:
                pull = pull - float(pull @ line[1]) * line[1]
            offsets.append(float((root.centroid - joints[joint]) @ pull))
            errors.append(float((joints[joint] - truth[joint]) @ pull))
            lengths.append(float(pull @ pull))
    d, e, n = np.array(offsets), np.array(errors), np.array(lengths)
    # error after the pull along pull: e + w d |pull|^2 (in units of pull's length)
    weight = -float(d @ e) / float((d * d) @ n)
    scale = np.sqrt(np.maximum(n, 1e-12))
    print(
        f"{len(d)} calibration shoulders: rms along the pull "
        f"{np.sqrt(np.mean((e / scale) ** 2)) * 100:.2f} cm"
        f" -> {np.sqrt(np.mean(((e + weight * d * n) / scale) ** 2)) * 100:.2f}"
    )
    return round(weight, 2)


def frame0_fit(rings: init.RingPlacement) -> tuple[float, float, float]:
    """``rings.shoulder_bulk`` as shipped (``SHOULDER_BULK``, ``ROOT_PULL_BULK``): frame 0 of
    every protocol cell placed without the shift, fitted on all rows."""
    base = protocol.run_protocol(
        n_frames=1,
        params=init.InitialParams(rings=dataclasses.replace(rings, shoulder_bulk=None)),
    )
    return fit_all_rows(bulk_rows(base, rings))


def held_out_bulk_run(
    base: protocol.ProtocolRun,
    shapes: list[str] | None,
    motions: tuple[protocol.MotionSource, ...],
    n_frames: int,
    rings: init.RingPlacement = init.OWN_ARM_PLACEMENT,
) -> protocol.ProtocolRun:
    """Every cell placed with ``rings`` plus a ``shoulder_bulk`` fitted on the rows (from
    ``base``, ``rings`` without it) of the cells sharing neither its shape nor its motion.
    Prints each fold's constants' range."""
    rows = bulk_rows(base, rings)
    print(f"shoulder bulk fitted on all {len(rows.shape)} rows: {fit_all_rows(rows)}")
    runs, fitted = [], []
    for shape in shapes if shapes is not None else list(protocol.PROTOCOL_SHAPES):
        for source in motions:
            train = (rows.shape != shape) & (rows.motion != source.name)
            bulk = fit_shoulder_bulk(rows.upper[train], rows.forearm[train], rows.error[train])
            fitted.append(bulk)
            rp = dataclasses.replace(rings, shoulder_bulk=bulk)
            runs.append(
                protocol.run_protocol(
                    shapes=[shape],
                    motions=(source,),
                    n_frames=n_frames,
                    params=init.InitialParams(rings=rp),
                )
            )
    constants = np.array(fitted)
    print(
        "shoulder bulk fitted per cell (held out): ratio "
        + ", ".join(f"{r:g} x{int((constants[:, 0] == r).sum())}" for r in BULK_RATIOS)
        + f"; inward {constants[:, 1].min():.2f}-{constants[:, 1].max():.2f}"
        f", forward {constants[:, 2].min():.2f}-{constants[:, 2].max():.2f}"
    )
    arrays = {
        key: np.concatenate([getattr(r, key) for r in runs])
        for key in protocol._RUN_ARRAYS
        if key != "cell"
    }
    cell = np.concatenate([np.full(len(r.cell), i) for i, r in enumerate(runs)])
    return protocol.ProtocolRun(**arrays, cell=cell, fps=runs[0].fps)


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calibrate-root", action="store_true", help="shoulder_root's weight")
    parser.add_argument(
        "--across", action="store_true", help="--calibrate-root across the upper-arm line"
    )
    parser.add_argument(
        "--fit-frame0", action="store_true", help="SHOULDER_BULK and ROOT_PULL_BULK, every cell"
    )
    args = parser.parse_args()
    if args.calibrate_root:
        print("shoulder_root weight:", calibrate_root_weight(init.SHOULDER_ROOT[0], args.across))
    if args.fit_frame0:
        print("SHOULDER_BULK:", frame0_fit(init.OWN_ARM_PLACEMENT))
        print("ROOT_PULL_BULK:", frame0_fit(init.ROOT_PULL_PLACEMENT))

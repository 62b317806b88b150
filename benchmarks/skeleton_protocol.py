"""The skeleton's training and validation protocol: many bodies x many motions, with truth.

A *cell* is one (shape, motion) pair: a short clean mesh sequence of the simulated MakeHuman
body (``drivers.sim``), shaped by one entry of :data:`PROTOCOL_SHAPES` and posed by one entry
of :data:`PROTOCOL_MOTIONS`, with the ground-truth joints of the rig.  Every figure that the
docs quote is scored leave-one-shape-out *and* leave-one-motion-out: whatever is fitted for a
cell is fitted on the cells that share neither its shape nor its motion
(:func:`held_out_mask`).

Shapes: each of the twelve MakeHuman targets of the packaged asset alone, at its own height
(1.50-1.95 m) and girth (0.85-1.2), and three mixtures.  None of them is one of the four
``BODY_SHAPES`` that the acceptance tests of ``tests/test_skeleton_sequence.py`` score, so
those tests stay held out by shape.

Motions: every BVH of ``../shared/data/bvh`` (three naming styles) at a start time past its
T-pose, and six procedural actions (the three the calibration uses and three standing arm
poses, ``drivers.sim.actions.ARM_ACTIONS``).  The BVHs are real data: when the folder is
absent only the procedural actions are used (and the protocol says so).
"""

from __future__ import annotations

import functools
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drivers.sim.actions import make_action
from drivers.sim.body import BodyModel, BodyShape, load_body_asset
from drivers.sim.bvh import bvh_motion
from drivers.sim.motion import Motion

BVH_DIR = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "bvh"

PROTOCOL_SHAPES: dict[str, BodyShape] = {
    "african-female-young": BodyShape(
        targets=(("african-female-young", 1.0),), height_m=1.62, girth=0.95
    ),
    "african-male-old": BodyShape(targets=(("african-male-old", 1.0),), height_m=1.80),
    "asian-female-old": BodyShape(targets=(("asian-female-old", 1.0),), height_m=1.50, girth=1.05),
    "asian-male-young": BodyShape(targets=(("asian-male-young", 1.0),), height_m=1.70, girth=0.9),
    "caucasian-male-old": BodyShape(targets=(("caucasian-male-old", 1.0),), height_m=1.76),
    "caucasian-male-young": BodyShape(
        targets=(("caucasian-male-young", 1.0),), height_m=1.95, girth=0.95
    ),
    "heavy-woman": BodyShape(
        targets=(("universal-female-old-averagemuscle-maxweight", 1.0),), height_m=1.63, girth=1.2
    ),
    "muscular-woman": BodyShape(
        targets=(("universal-female-young-maxmuscle-minweight", 1.0),), height_m=1.72
    ),
    "slim-woman": BodyShape(
        targets=(("universal-female-young-minmuscle-minweight", 1.0),), height_m=1.58, girth=0.85
    ),
    "muscular-heavy-man": BodyShape(
        targets=(("universal-male-old-maxmuscle-maxweight", 1.0),), height_m=1.84, girth=1.15
    ),
    "heavy-man": BodyShape(
        targets=(("universal-male-young-averagemuscle-maxweight", 1.0),), height_m=1.78, girth=1.2
    ),
    "slim-man": BodyShape(
        targets=(("universal-male-young-minmuscle-minweight", 1.0),), height_m=1.90, girth=0.85
    ),
    "young-woman-mix": BodyShape(
        targets=(
            ("african-female-young", 0.5),
            ("universal-female-young-minmuscle-minweight", 0.5),
        ),
        height_m=1.55,
    ),
    "heavy-woman-mix": BodyShape(
        targets=(
            ("asian-female-old", 0.6),
            ("universal-female-old-averagemuscle-maxweight", 1.0),
        ),
        height_m=1.68,
        girth=1.1,
    ),
    "muscular-man-mix": BodyShape(
        targets=(("caucasian-male-young", 0.7), ("universal-male-old-maxmuscle-maxweight", 0.8)),
        height_m=1.86,
        girth=1.05,
    ),
}
"""The protocol's bodies: every target alone, and mixed; heights 1.50-1.95 m, girth 0.85-1.2."""


@dataclass(frozen=True)
class MotionSource:
    """One motion of the protocol: a procedural action or a BVH take, from ``start_s``."""

    name: str
    source: str
    """an action name of ``drivers.sim.actions`` or a BVH file stem"""
    start_s: float
    is_bvh: bool


PROTOCOL_MOTIONS: tuple[MotionSource, ...] = (
    MotionSource("arm-stretch", "arm-stretch", 0.7, False),
    MotionSource("walk", "walk", 1.0, False),
    MotionSource("squat", "squat", 1.2, False),
    MotionSource("131_01 walk", "131_01", 2.5, True),
    MotionSource("131_03 hop", "131_03", 3.0, True),
    MotionSource("01_01 jumps", "01_01", 6.0, True),
    MotionSource("10_01 kick", "10_01", 2.0, True),
    MotionSource("10_03 kick", "10_03", 1.2, True),
    MotionSource("11_01 kick", "11_01", 2.6, True),
    MotionSource("arms-forward", "arms-forward", 0.75, False),
    MotionSource("arms-raised", "arms-raised", 1.0, False),
    MotionSource("arms-crossed", "arms-crossed", 1.0, False),
)
"""The protocol's motions: six procedural actions, six CMU takes (all three BVH naming
styles, the soccer kicks included), each from a start time past its T-pose.  The last three
(issue 11's ninth round) hold the arms forward, overhead in front, and crossed in front of the
trunk, so that leaving one motion out still leaves each arm pose in the training set."""

ORIGINAL_MOTIONS: tuple[str, ...] = tuple(m.name for m in PROTOCOL_MOTIONS[:9])
"""The nine motions of the protocol before the ninth round: the table over them alone stays
comparable with the earlier rounds' figures."""


def available_motions() -> tuple[MotionSource, ...]:
    """The motions whose data is here (the BVH takes need ``../shared/data/bvh``)."""
    return tuple(
        m for m in PROTOCOL_MOTIONS if not m.is_bvh or (BVH_DIR / f"{m.source}.bvh").is_file()
    )


@dataclass(frozen=True, eq=False)
class Cell:
    """One clean mesh sequence of the protocol.

    vertices : (T, V, 3) float, faces : (F, 3) int, truth : (T, 20, 3) float, world metres
    """

    shape: str
    motion: str
    vertices: np.ndarray
    faces: np.ndarray
    truth: np.ndarray
    fps: float


@functools.cache
def body_of(shape: str) -> BodyModel:
    return BodyModel(load_body_asset(), PROTOCOL_SHAPES[shape])


def motion_of(source: MotionSource, body: BodyModel) -> Motion:
    if source.is_bvh:
        return bvh_motion(BVH_DIR / f"{source.source}.bvh", body, start_s=source.start_s)
    return make_action(source.source, body)


def make_cell(shape: str, source: MotionSource, n_frames: int, fps: float) -> Cell:
    """``n_frames`` posed meshes at ``fps`` from the motion's start (BVH clips are already cut
    there; actions start at ``start_s``)."""
    body = body_of(shape)
    motion = motion_of(source, body)
    offset = 0.0 if source.is_bvh else source.start_s
    vertices, truth = [], []
    for k in range(n_frames):
        posed = body.pose(motion.pose_at(offset + k / fps))
        vertices.append(posed.vertices.astype(np.float64))
        truth.append(posed.joints)
    return Cell(shape, source.name, np.array(vertices), body.faces, np.array(truth), fps)


def cells(
    shapes: list[str] | None = None,
    motions: tuple[MotionSource, ...] | None = None,
    n_frames: int = 4,
    fps: float = 10.0,
) -> Iterator[Cell]:
    """Every (shape, motion) cell, shapes outermost."""
    for shape in shapes if shapes is not None else list(PROTOCOL_SHAPES):
        for source in motions if motions is not None else available_motions():
            yield make_cell(shape, source, n_frames, fps)


def held_out_mask(shapes: np.ndarray, motions: np.ndarray, shape: str, motion: str) -> np.ndarray:
    """Training rows for the cell (shape, motion): neither its shape nor its motion.

    shapes, motions : (N,) str labels of the rows -> (N,) bool
    """
    return (shapes != shape) & (motions != motion)


# --- running and scoring -------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ProtocolRun:
    """Per-frame skeletons of every cell, before any fitted correction.

    shape, motion : (N,) str, cell of each frame; cell : (N,) int; joints : (N, 20, 3) placed
    by the ring placement alone; confidence : (N, 20); features : (N, N_FEATURES);
    truth : (N, 20, 3); seconds : (N,) time of ``initial_skeleton`` per frame;
    neck_anchored : (N, 2) bool, shoulders placed from the neck (``FrameSkeleton``)
    """

    shape: np.ndarray
    motion: np.ndarray
    cell: np.ndarray
    joints: np.ndarray
    confidence: np.ndarray
    features: np.ndarray
    truth: np.ndarray
    seconds: np.ndarray
    neck_anchored: np.ndarray
    fps: float

    def subset(self, shapes: list[str] | None, motions: list[str] | None) -> ProtocolRun:
        """The frames of the cells whose shape and motion are in ``shapes`` / ``motions``
        (None: all), cells renumbered."""
        keep = np.ones(len(self.cell), dtype=bool)
        if shapes is not None:
            keep &= np.isin(self.shape, shapes)
        if motions is not None:
            keep &= np.isin(self.motion, motions)
        _, cell = np.unique(self.cell[keep], return_inverse=True)
        arrays = {k: getattr(self, k)[keep] for k in _RUN_ARRAYS if k != "cell"}
        return ProtocolRun(**arrays, cell=cell, fps=self.fps)

    def save(self, path: Path) -> None:
        np.savez_compressed(path, fps=self.fps, **{k: getattr(self, k) for k in _RUN_ARRAYS})

    @classmethod
    def load(cls, path: Path) -> ProtocolRun:
        with np.load(path) as data:
            arrays = {k: data[k] for k in _RUN_ARRAYS if k in data}
            fps = float(data["fps"])
        if "neck_anchored" not in arrays:
            # caches written before the flag: a neck-anchored shoulder is the one whose
            # confidence is 0.6 of shoulder_center's (initial._place_shoulders)
            conf = arrays["confidence"]
            sc = conf[:, 2:3]
            arrays["neck_anchored"] = np.isclose(conf[:, [4, 8]], 0.6 * sc) & (sc > 0)
        arrays["features"] = _with_trunk_pitch(arrays["features"], arrays["joints"])
        return cls(**arrays, fps=fps)


def concat_runs(*runs: ProtocolRun) -> ProtocolRun:
    """One run of every frame of ``runs`` (same fps), cells renumbered in order (a cache of
    the new motions' cells appended to an earlier run's: ``python
    benchmarks/skeleton_protocol.py --merge OUT IN...``)."""
    arrays = {k: np.concatenate([getattr(r, k) for r in runs]) for k in _RUN_ARRAYS if k != "cell"}
    cell, offset = [], 0
    for r in runs:
        _, index = np.unique(r.cell, return_inverse=True)
        cell.append(index + offset)
        offset += int(index.max()) + 1 if len(index) else 0
    return ProtocolRun(**arrays, cell=np.concatenate(cell), fps=runs[0].fps)


def _with_trunk_pitch(features: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """Caches written before issue 11's seventh round lack the last feature, the trunk's pitch:
    it is measured here from the cached joints (the placement, after the inside step, which
    moves a trunk joint by millimetres at most; the placement itself measures it before).

    features : (N, F) float, joints : (N, 20, 3) -> (N, N_FEATURES)"""
    from stc_service.skeleton.body_fit import N_FEATURES, trunk_pitch

    if features.shape[1] == N_FEATURES:
        return features
    pitch = np.array([trunk_pitch(j) for j in joints])[:, None]
    pitch[~np.isfinite(features).all(axis=1)] = np.nan
    return np.concatenate([features, pitch], axis=1)


_RUN_ARRAYS = (
    "shape",
    "motion",
    "cell",
    "joints",
    "confidence",
    "features",
    "truth",
    "seconds",
    "neck_anchored",
)


def run_protocol(
    shapes: list[str] | None = None,
    motions: tuple[MotionSource, ...] | None = None,
    n_frames: int = 5,
    fps: float = 30.0,
    params: object = None,
) -> ProtocolRun:
    """The ring placement (no correction) on every frame of every cell."""
    import time

    from stc_service.skeleton.body_fit import N_FEATURES
    from stc_service.skeleton.initial import InitialParams, MeshRejected, initial_skeleton

    base = params if isinstance(params, InitialParams) else InitialParams()
    base = InitialParams(
        placement=base.placement, segment=base.segment, rings=base.rings, correction=None
    )
    rows: dict[str, list] = {k: [] for k in _RUN_ARRAYS}
    for index, cell in enumerate(cells(shapes, motions, n_frames, fps)):
        for vertices, truth in zip(cell.vertices, cell.truth, strict=True):
            started = time.perf_counter()
            try:
                sk = initial_skeleton(vertices, cell.faces, base)
                joints, conf, feats = sk.joints, sk.confidence, sk.features
                anchored = sk.neck_anchored
            except MeshRejected:
                joints = np.full((20, 3), np.nan)
                conf, feats = np.zeros(20), np.full(N_FEATURES, np.nan)
                anchored = np.zeros(2, dtype=bool)
            rows["seconds"].append(time.perf_counter() - started)
            for key, value in (
                ("shape", cell.shape),
                ("motion", cell.motion),
                ("cell", index),
                ("joints", joints),
                ("confidence", conf),
                ("features", feats),
                ("truth", truth),
                ("neck_anchored", anchored),
            ):
                rows[key].append(value)
    return ProtocolRun(**{k: np.array(v) for k, v in rows.items()}, fps=fps)


@dataclass(frozen=True)
class CellScore:
    """Figures of one held-out cell (final stage).

    bias : (20, 3) float, m, the mean error vector of each joint in the subject's true body
    frame (x: right hip -> left hip, y forward, z up); bone_cv : (19,) float, each bone's
    length coefficient of variation over the sequence
    """

    shape: str
    motion: str
    mpjpe: float
    pck_2cm: float
    pck_5cm: float
    completeness: float
    swapped_frames: int
    bias: np.ndarray
    bone_cv: np.ndarray
    per_joint: np.ndarray
    """(20,) float, m, mean error of each joint"""


def bone_length_cv(joints: np.ndarray) -> np.ndarray:
    """(19,) coefficient of variation of every bone's length over joints (T, 20, 3)."""
    from stc_service.skeleton.joints import BONES

    lengths = np.array([np.linalg.norm(joints[:, c] - joints[:, p], axis=1) for p, c in BONES])
    return np.nanstd(lengths, axis=1) / np.nanmean(lengths, axis=1)


def score_cell(
    shape: str, motion: str, pred: np.ndarray, truth: np.ndarray, fps: float
) -> CellScore:
    from stc_service.skeleton.body_fit import body_frame
    from stc_service.skeleton.joints import LEFT_ARM, LEFT_LEG, RIGHT_ARM, RIGHT_LEG
    from stc_service.skeleton.metrics import limb_swap_frames

    if not np.isfinite(pred).any():
        # every mesh rejected: no joint found; the means over the cell are NaN, not an error
        n_frames, n_joints = pred.shape[:2]
        return CellScore(
            shape,
            motion,
            float("nan"),
            0.0,
            0.0,
            0.0,
            0,
            np.full((n_joints, 3), np.nan),
            np.full(n_joints - 1, np.nan),
            np.full(n_joints, np.nan),
        )
    error = pred - truth
    distance = np.linalg.norm(error, axis=2)
    found = np.isfinite(distance)
    frames = [body_frame(t) for t in truth]
    local = np.array([error[k] @ f for k, f in enumerate(frames) if f is not None])
    arms, _ = limb_swap_frames(pred, truth, LEFT_ARM, RIGHT_ARM)
    legs, _ = limb_swap_frames(pred, truth, LEFT_LEG, RIGHT_LEG)
    return CellScore(
        shape=shape,
        motion=motion,
        mpjpe=float(np.nanmean(distance)),
        pck_2cm=float(np.mean(found & (np.nan_to_num(distance, nan=1.0) < 0.02))),
        pck_5cm=float(np.mean(found & (np.nan_to_num(distance, nan=1.0) < 0.05))),
        completeness=float(found.mean()),
        swapped_frames=int(np.sum(arms | legs)),
        bias=np.nanmean(local, axis=0),
        bone_cv=bone_length_cv(pred),
        per_joint=np.nanmean(distance, axis=0),
    )


def final_stage(
    joints: np.ndarray, confidence: np.ndarray, adjust: object = None, stage: str = "final"
) -> np.ndarray:
    """The product's sequence step: left/right alignment, then the temporal adjustment.

    joints : (T, 20, 3), confidence : (T, 20) -> final joints (T, 20, 3) (``stage="aligned"``:
    after the alignment only)."""
    from stc_service.skeleton.align import align_left_right
    from stc_service.skeleton.temporal import AdjustParams, adjust_sequence

    aligned = align_left_right(joints, confidence)
    if stage == "aligned":
        return np.asarray(aligned.joints)
    params = adjust if isinstance(adjust, AdjustParams) else None
    return np.asarray(adjust_sequence(aligned.joints, aligned.confidence, params).joints)


def score_run(
    run: ProtocolRun,
    corrected: bool,
    adjust: object = None,
    ridge: float = 1e-4,
    stage: str = "final",
    per_sequence: bool = True,
    follow_neck: bool = False,
    robust: bool = True,
    pitch: bool = True,
) -> list[CellScore]:
    """Every cell's figures at ``stage`` ("aligned" or "final"); ``corrected``: each cell's
    trunk joints moved by a ``body_fit`` correction fitted leave-one-shape-out and
    leave-one-motion-out, with the sequence's median body (``per_sequence``) or each frame's
    own measurements; ``follow_neck``: neck-anchored shoulders move with shoulder_center
    (measured worse, not the product's); ``robust=False``: the correction as before issue 11's
    fourth round (plain least squares, no bound on the features); ``pitch=False``: no joint
    fitted on the trunk's pitch (as before the seventh round)."""
    import dataclasses

    from stc_service.skeleton.body_fit import (
        POSE_JOINTS,
        apply_correction,
        correct_sequence,
        fit_correction,
    )

    scores = []
    for index in np.unique(run.cell):
        rows = run.cell == index
        shape, motion = str(run.shape[rows][0]), str(run.motion[rows][0])
        joints = run.joints[rows]
        if corrected:
            train = held_out_mask(run.shape, run.motion, shape, motion)
            fit = fit_correction(
                run.joints[train],
                run.features[train],
                run.truth[train],
                ridge,
                **({} if robust else {"huber": None}),
                pose_joints=POSE_JOINTS if pitch else (),
            )
            if not robust:
                fit = dataclasses.replace(fit, feature_range=None)
            anchored = run.neck_anchored[rows] if follow_neck else None
            if per_sequence:
                joints = correct_sequence(joints, run.features[rows], fit, anchored)
            else:
                joints = np.array(
                    [
                        apply_correction(j, f, fit, None if anchored is None else anchored[k])
                        for k, (j, f) in enumerate(zip(joints, run.features[rows], strict=True))
                    ]
                )
        if np.isfinite(joints).any():
            final = final_stage(joints, run.confidence[rows], adjust, stage)
        else:
            final = joints  # every mesh of the cell rejected: nothing to align or adjust
        scores.append(score_cell(shape, motion, final, run.truth[rows], run.fps))
    return scores


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description="merge protocol caches (ProtocolRun npz)")
    parser.add_argument("--merge", nargs="+", type=Path, metavar=("OUT", "IN"), required=True)
    args = parser.parse_args()
    out, *inputs = args.merge
    if not inputs or out.exists():
        raise SystemExit("--merge OUT IN...: OUT must not exist and at least one IN is needed")
    merged = concat_runs(*(ProtocolRun.load(p) for p in inputs))
    merged.save(out)
    print(
        f"{out}: {len(set(merged.shape))} shapes x {len(set(merged.motion))} motions, "
        f"{len(merged.cell)} frames"
    )

"""Benchmark of the per-frame STC skeleton (stage 1): time per stage and MPJPE per variant,
with skeletor's TEASAR beside it as a baseline.

    python benchmarks/bench_skeleton.py              # timing at 10k/30k/100k vertices + MPJPE
    python benchmarks/bench_skeleton.py --no-hull    # skip the (slower) visual-hull meshes
    python benchmarks/bench_skeleton.py --no-teasar  # skip the TEASAR baseline
    python benchmarks/bench_skeleton.py --timing-only --no-teasar  # time per frame, before/after
    python benchmarks/bench_skeleton.py --calibrate  # refit RingPlacement on the sim body
    python benchmarks/bench_skeleton.py --protocol   # leave-one-shape/motion-out table

``--protocol`` runs the protocol of ``benchmarks/skeleton_protocol.py`` (15 bodies x 9
motions, clean meshes) and prints, per held-out (shape, motion) cell, the final stage's MPJPE,
PCK@2cm/5cm, completeness, swapped frames, bone-length CV and the joint with the largest bias;
then the per-shape and per-motion means, the worst cell, and the per-joint bias vector in the
body frame, for the ring placement alone ("today") and with the body-fit correction fitted
without the cell's shape and motion.  ``--protocol-cache FILE`` keeps the per-frame skeletons
between runs; ``--fit-all`` prints the correction fitted on every cell (the shipped one);
``--protocol-shapes a,b,c`` / ``--protocol-motions x,y`` run a subset while iterating;
``--protocol-own-arms`` also runs the opt-in ``initial.OWN_ARM_PLACEMENT`` (the upper arm's
webbing judged against the arm's own forearm, bent elbows where the bone axes meet) on the
same meshes in the same run, and prints both summaries and the time ratio, with its
alternatives beside it (``OWN_ARM_ALTERNATIVES``, among them the opt-in root pull,
``initial.ROOT_PULL_PLACEMENT``, and its shoulder bulk fitted per cell held out).

Meshes: the simulated MakeHuman body (drivers.sim) posed by the built-in actions, four body
shapes; resampled to 10k / 30k / 100k vertices (midpoint subdivision + grid clustering);
and rebuilt as a visual hull (tests/hull_meshes.visual_hull, 1 cm voxels), which webs the
crotch and armpits.  Prints figures only; asserts nothing.

Baseline: TEASAR (``skeletor.skeletonize.by_teasar``, ``pip install skeletor``; skipped with
a message when it is missing) on the same meshes in the same run.  TEASAR gives a tree of
surface vertices, not labelled joints, so its error is an *oracle* error: the distance from
each true joint to its nearest skeleton node, a lower bound on what any joint labelling of
that skeleton could reach.  Ours is the plain per-joint error (MPJPE).  TEASAR's nodes lie on
the surface by construction, so joints inside the trunk stay far from them; skeletor's
``recenter_vertices`` left them in place on these meshes (it counts surface nodes as inside,
and its inward step is one mesh unit, sized for nanometre meshes).
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from benchmarks import skeleton_protocol as protocol  # noqa: E402
from benchmarks.shoulder_bulk_protocol import held_out_bulk_run  # noqa: E402
from drivers.sim.actions import ACTIONS, make_action  # noqa: E402
from drivers.sim.body import BODY_SHAPES, BodyModel, load_body_asset  # noqa: E402
from stc_service.skeleton import initial as init  # noqa: E402
from stc_service.skeleton.joints import JOINT_NAMES, N_JOINTS, Joint  # noqa: E402
from stc_service.skeleton.mesh import clean_mesh, coarsen_mesh, edge_graph  # noqa: E402
from stc_service.skeleton.segment import (  # noqa: E402
    Limb,
    Segmentation,
    find_extremities,
    segment_body,
)
from stc_service.skeleton.temporal import AdjustParams  # noqa: E402
from tests.hull_meshes import visual_hull  # noqa: E402

Frame = tuple[str, np.ndarray, np.ndarray, np.ndarray]  # name, vertices, faces, true joints
T = TypeVar("T")

TEASAR_INV_DIST_M = 0.05
"""TEASAR's invalidation distance (m): the level of detail of its skeleton (3 cm gave 0.1-0.3 cm
lower oracle errors at 2-3x the time, 10 cm 0.2-0.5 cm higher)."""


CALIBRATION_TIMES: dict[str, tuple[float, ...]] = {
    "arm-stretch": (0.35, 1.6, 2.1, 2.6),
    "walk": (0.0, 5 / 3, 10 / 3, 5.0),
    "squat": (0.0, 0.8, 1.0, 2.3),
}
"""Seconds into each built-in action of the calibration frames.  They stay out of every
window the tests score (tests/test_skeleton_sequence.py checks it), and out of the poses
those windows hold: no arms-overhead (arm-stretch 1.0-1.4 s) and no squat bottom
(1.4-1.9 s, knees at 86-89 degrees) is calibrated on."""


def frames(
    shapes: list[str], times: dict[str, tuple[float, ...]] = CALIBRATION_TIMES
) -> list[Frame]:
    """The posed body of every shape at ``times[action]`` of every built-in action."""
    out = []
    for shape in shapes:
        body = BodyModel(load_body_asset(), BODY_SHAPES[shape])
        for action in ACTIONS:
            motion = make_action(action, body)
            for t in times[action]:
                p = body.pose(motion.pose_at(float(t)))
                out.append(
                    (f"{shape} {action}@{t:.2f}", p.vertices.astype(np.float64), p.faces, p.joints)
                )
    return out


def subdivide(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split every triangle in four at its edge midpoints."""
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    edges, inv = np.unique(e, axis=0, return_inverse=True)
    mid = inv.reshape(3, -1).T + len(vertices)
    v = np.concatenate([vertices, 0.5 * (vertices[edges[:, 0]] + vertices[edges[:, 1]])])
    a, b, c = faces.T
    f = np.concatenate(
        [
            np.c_[a, mid[:, 0], mid[:, 2]],
            np.c_[mid[:, 0], b, mid[:, 1]],
            np.c_[mid[:, 2], mid[:, 1], c],
            mid,
        ]
    )
    return v, f


def resample(vertices: np.ndarray, faces: np.ndarray, target: int) -> tuple[np.ndarray, np.ndarray]:
    """About ``target`` vertices: subdivide until above it, then cluster down to it."""
    v, f = vertices, faces.astype(np.int64)
    while len(v) < target:
        v, f = subdivide(v, f)
    m = coarsen_mesh(clean_mesh(v, f), target)
    return m.vertices, m.faces


def timed(fn: Callable[..., T], *args: object) -> tuple[T, float]:
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


def stage_times(
    v: np.ndarray, f: np.ndarray, params: init.InitialParams
) -> tuple[list[float], init.FrameSkeleton]:
    """Seconds per stage for one mesh, and the skeleton."""
    facing = np.array([0.0, 1.0, 0.0])
    cleaned, t_clean = timed(clean_mesh, v, f)
    working, t_coarse = timed(coarsen_mesh, cleaned, params.segment.max_graph_vertices)
    graph, t_graph = timed(edge_graph, working.vertices, working.faces)
    _, t_ext = timed(find_extremities, graph, working.vertices, params.segment)
    seg, t_seg = timed(segment_body, working, params.segment, facing)
    _, t_rings = timed(init._place_rings, seg, params)
    _, t_paper = timed(init._place_paper, seg, True)
    sk, t_total = timed(init.initial_skeleton, v, f, params)
    return [
        t_clean,
        t_coarse,
        t_graph,
        t_ext,
        t_seg - t_graph - t_ext,
        t_rings,
        t_paper,
        t_total,
    ], sk


def bench_stages(
    frame: Frame,
    targets: tuple[int, ...] = (10_000, 30_000, 100_000),
    repeats: int = 3,
    teasar: bool = True,
) -> None:
    params = init.InitialParams()
    # the placement before the body-fit work (no features, no correction, no inside step)
    before = init.InitialParams(
        correction=None,
        measure_body=False,
        rings=dataclasses.replace(params.rings, min_joint_depth=0.0),
    )
    print("\nper-stage time per frame (s), median of", repeats, "runs, one core")
    heads = ("clean", "coarsen", "graph", "extrem.", "segment", "rings", "paper", "total")
    print(f"{'vertices':>9} " + " ".join(f"{h:>7s}" for h in heads) + "  MPJPE")
    baseline = []
    for target in targets:
        v, f = resample(frame[1], frame[2], target)
        runs = [stage_times(v, f, params) for _ in range(repeats)]
        med = np.median(np.array([r[0] for r in runs]), axis=0)
        err = np.nanmean(np.linalg.norm(runs[-1][1].joints - frame[3], axis=1)) * 100
        old = float(
            np.median([timed(init.initial_skeleton, v, f, before)[1] for _ in range(repeats)])
        )
        print(
            f"{len(v):>9d} " + " ".join(f"{x:>7.3f}" for x in med) + f"  {err:.2f} cm   "
            f"(without the body fit {old:.3f} s: ratio {med[-1] / old:.2f})"
        )
        if teasar:
            seconds, nodes, oracle = teasar_oracle(v, f, frame[3])
            baseline.append((len(v), med[-1], err, seconds, nodes, oracle))
    print(
        "  segment = distance fields, labelling, sides, patches (graph and extremities excluded);"
    )
    print("  total = initial_skeleton end to end (meshes above 30k vertices are coarsened first)")
    if baseline:
        print(
            f"\nTEASAR baseline on the same meshes ({frame[0]}; inv_dist {TEASAR_INV_DIST_M} m, "
            "one run)"
        )
        print(
            f"{'vertices':>9} {'ours s':>8} {'ours MPJPE':>11} {'TEASAR s':>9} {'nodes':>6} "
            f"{'oracle mean':>12} {'oracle max':>11}"
        )
        for n, ours_s, ours_err, seconds, nodes, oracle in baseline:
            print(
                f"{n:>9d} {ours_s:>8.3f} {ours_err:>8.2f} cm {seconds:>9.2f} {nodes:>6d} "
                f"{np.mean(oracle):>9.2f} cm {np.max(oracle):>8.2f} cm"
            )


def teasar_available() -> bool:
    if importlib.util.find_spec("skeletor") is None:
        print("\nskeletor is not installed: TEASAR baseline skipped (pip install skeletor)")
        return False
    return True


def teasar_oracle(
    vertices: np.ndarray, faces: np.ndarray, truth: np.ndarray
) -> tuple[float, int, np.ndarray]:
    """TEASAR on one mesh: (seconds, skeleton nodes, oracle error (20,) cm), where the oracle
    error of a true joint is its distance to the nearest skeleton node."""
    import skeletor
    from scipy.spatial import cKDTree

    t0 = time.perf_counter()
    skeleton = skeletor.skeletonize.by_teasar(
        (vertices, faces), inv_dist=TEASAR_INV_DIST_M, progress=False
    )
    seconds = time.perf_counter() - t0
    nodes = np.asarray(skeleton.vertices, dtype=np.float64)
    distance, _ = cKDTree(nodes).query(truth)
    return seconds, len(nodes), distance * 100


def evaluate_teasar(
    data: list[Frame],
    label: str,
    mesh: Callable[[Frame], tuple[np.ndarray, np.ndarray]] | None = None,
) -> np.ndarray:
    """TEASAR's oracle error (N, 20) cm on ``data``, with its time per frame printed."""
    errors, seconds = [], []
    for frame in data:
        v, f = mesh(frame) if mesh is not None else (frame[1], frame[2])
        s, _, oracle = teasar_oracle(v, f, frame[3])
        seconds.append(s)
        errors.append(oracle)
    e = np.array(errors)
    print(
        f"\n{label}: {len(data)} frames, oracle error {e.mean():.2f} cm "
        f"(nearest node to each true joint), within 5 cm {np.mean(e < 5) * 100:.1f} %, "
        f"within 10 cm {np.mean(e < 10) * 100:.1f} %, {np.mean(seconds):.2f} s/frame"
    )
    return e


def evaluate(
    data: list[Frame],
    params: init.InitialParams,
    label: str,
    mesh: Callable[[Frame], tuple[np.ndarray, np.ndarray]] | None = None,
) -> np.ndarray:
    errors, rejected, flagged, seconds = [], 0, 0, []
    for frame in data:
        v, f = mesh(frame) if mesh is not None else (frame[1], frame[2])
        t0 = time.perf_counter()
        try:
            sk = init.initial_skeleton(v, f, params)
        except init.MeshRejected:
            rejected += 1
            continue
        seconds.append(time.perf_counter() - t0)
        flagged += int(not sk.graph_ok)
        errors.append(np.linalg.norm(sk.joints - frame[3], axis=1))
    e = np.array(errors) * 100
    found = np.isfinite(e)
    print(
        f"\n{label}: {len(data)} frames, {rejected} rejected, {flagged} flagged, "
        f"MPJPE {np.nanmean(e):.2f} cm, PCK@5cm {np.mean(e[found] < 5) * 100:.1f} %, "
        f"PCK@10cm {np.mean(e[found] < 10) * 100:.1f} %, completeness {found.mean() * 100:.1f} %, "
        f"{np.mean(seconds):.2f} s/frame"
    )
    return e


def joint_table(results: dict[str, np.ndarray]) -> None:
    names = list(results)
    print("\nper-joint MPJPE (cm), mean / max")
    print(f"  {'joint':16s} " + " ".join(f"{n:>16s}" for n in names))
    for j in range(N_JOINTS):
        cells = [
            f"{np.nanmean(results[n][:, j]):7.2f} /{np.nanmax(results[n][:, j]):6.1f}"
            for n in names
        ]
        print(f"  {JOINT_NAMES[j]:16s} " + " ".join(f"{c:>16s}" for c in cells))


# --- calibration --------------------------------------------------------------------------

_RING_FIELDS = {
    "hand_ring": ((Limb.ARM_L, Joint.HAND_LEFT), (Limb.ARM_R, Joint.HAND_RIGHT)),
    "wrist_ring": ((Limb.ARM_L, Joint.WRIST_LEFT), (Limb.ARM_R, Joint.WRIST_RIGHT)),
    "elbow_ring": ((Limb.ARM_L, Joint.ELBOW_LEFT), (Limb.ARM_R, Joint.ELBOW_RIGHT)),
    "foot_ring": ((Limb.LEG_L, Joint.FOOT_LEFT), (Limb.LEG_R, Joint.FOOT_RIGHT)),
    "ankle_ring": ((Limb.LEG_L, Joint.ANKLE_LEFT), (Limb.LEG_R, Joint.ANKLE_RIGHT)),
    "knee_ring": ((Limb.LEG_L, Joint.KNEE_LEFT), (Limb.LEG_R, Joint.KNEE_RIGHT)),
    "head_ring": ((Limb.HEAD, Joint.HEAD),),
}


def fit_knee_offsets(
    segs: list[tuple[Segmentation, np.ndarray]], rp: init.RingPlacement
) -> init.RingPlacement:
    """Least-squares shifts of the shin and thigh axes of the knees bent past the blend
    start: the axes' meeting point is linear in the two shifts, so one solve."""
    rows, rhs = [], []
    for seg, truth in segs:
        for limb, joint in ((Limb.LEG_L, Joint.KNEE_LEFT), (Limb.LEG_R, Joint.KNEE_RIGHT)):
            axes = init.bent_joint(seg, limb, rp.shin_axis, rp.thigh_axis, rp)
            field = seg.limbs[limb]
            if axes is None or field is None or axes.bend < rp.bend_blend[0]:
                continue
            m0 = axes.meet((0.0, 0.0), field.scale)
            shifted = [axes.meet(o, field.scale) - m0 for o in ((1.0, 0.0), (0.0, 1.0))]
            rows.append(np.stack(shifted, axis=1))
            rhs.append(truth[joint] - m0)
    if len(rows) < 4:
        return rp  # too few bent knees to fit: keep the current shifts
    x, *_ = np.linalg.lstsq(np.concatenate(rows), np.concatenate(rhs), rcond=None)
    offset = (round(float(x[0]), 4), round(float(x[1]), 4))
    print(f"  knee_bend_offset: {offset} from {len(rows)} bent knees")
    return dataclasses.replace(rp, knee_bend_offset=offset)


def fit_neck_line(
    segs: list[tuple[Segmentation, np.ndarray]], rp: init.RingPlacement
) -> init.RingPlacement:
    """Grid over the neck ring's level (0.15-0.25 of the head scale); per level the offset
    along the line is the mean projection of the true joint; keep the level that scores best."""
    best: tuple[float, float, float] | None = None
    for level in np.arange(0.15, 0.2501, 0.01):
        line = (rp.neck_line[0], round(float(level), 3))
        projections = []
        for seg, truth in segs:
            at_zero = init.neck_joint(seg, line, 0.0)
            at_one = init.neck_joint(seg, line, 1.0)
            if at_zero is not None and at_one is not None:
                step = at_one - at_zero
                d = truth[Joint.SHOULDER_CENTER] - at_zero
                projections.append(float(d @ step) / float(step @ step))
        offset = float(np.mean(projections))
        cost = 0.0
        for seg, truth in segs:
            p = init.neck_joint(seg, line, offset)
            cost += 1.0 if p is None else float(np.linalg.norm(p - truth[Joint.SHOULDER_CENTER]))
        if best is None or cost < best[0]:
            best = (cost, line[1], offset)
    assert best is not None
    return dataclasses.replace(
        rp, neck_line=(rp.neck_line[0], best[1]), neck_offset=round(best[2], 4)
    )


def fit_scale_ratios(data: list[Frame]) -> init.SegmentParams:
    """SegmentParams with ``arm_per_head_hand`` / ``leg_per_head_foot`` refit on ``data``:
    means of half the hand-to-hand (foot-to-foot) geodesic over the mean head-to-hand
    (head-to-foot) one."""
    sp_ = init.SegmentParams()
    arm, leg = [], []
    for _, v, f, _ in data:
        working = coarsen_mesh(clean_mesh(v, f), sp_.max_graph_vertices)
        head, al, ar, ll, lr = segment_body(working, sp_, np.array([0.0, 1.0, 0.0])).limbs
        assert head is not None and ll is not None and lr is not None
        leg.append(ll.distance[lr.tip] / (head.distance[ll.tip] + head.distance[lr.tip]))
        if al is not None and ar is not None:
            arm.append(al.distance[ar.tip] / (head.distance[al.tip] + head.distance[ar.tip]))
    return dataclasses.replace(
        sp_,
        arm_per_head_hand=round(float(np.mean(arm)), 4),
        leg_per_head_foot=round(float(np.mean(leg)), 4),
    )


def calibrate(
    data: list[Frame], rp: init.RingPlacement, segment: init.SegmentParams
) -> init.RingPlacement:
    """Refit ring levels (grid search) and local-frame offsets (means) on ``data``."""
    params = init.InitialParams(segment=segment, rings=rp)
    segs = []
    for _, v, f, truth in data:
        working = coarsen_mesh(clean_mesh(v, f), params.segment.max_graph_vertices)
        segs.append((segment_body(working, params.segment, np.array([0.0, 1.0, 0.0])), truth))
    levels = {}
    for name, pairs in _RING_FIELDS.items():
        grid = np.arange(max(0.02, getattr(rp, name) - 0.05), getattr(rp, name) + 0.05, 0.005)
        cost = np.zeros(len(grid))
        for seg, truth in segs:
            for limb, joint in pairs:
                merge = rp.merge_radius if name in ("hand_ring", "foot_ring") else 0.0
                for k, level in enumerate(grid):
                    ring = seg.ring(limb, float(level), merge)
                    cost[k] += (
                        1.0 if ring is None else float(np.linalg.norm(ring.centroid - truth[joint]))
                    )
        levels[name] = round(float(grid[int(np.argmin(cost))]), 3)
    rp = dataclasses.replace(rp, **levels)  # type: ignore[arg-type]
    rp = fit_neck_line(segs, fit_knee_offsets(segs, rp))
    params = init.InitialParams(segment=segment, rings=rp)
    hip, shoulder, trunk_sh, hip_c = [], [], [], []
    for seg, truth in segs:
        placer = init._place_rings(seg, params)
        axes = init._trunk_axes(placer, seg)
        neck = placer.get(Joint.SHOULDER_CENTER)
        head = seg.limbs[Limb.HEAD]
        if axes is None or neck is None or head is None:
            continue
        up, left, fwd = axes
        for limb, (hip_j, knee_j, _, _) in (
            (Limb.LEG_L, init._LEG_JOINTS[Limb.LEG_L]),
            (Limb.LEG_R, init._LEG_JOINTS[Limb.LEG_R]),
        ):
            line, knee, field = (
                init._axis_line(seg, limb, rp.thigh_axis, rp),
                placer.get(knee_j),
                seg.limbs[limb],
            )
            if line is None or knee is None or field is None:
                continue
            other = init._axis_line(
                seg, Limb.LEG_R if limb == Limb.LEG_L else Limb.LEG_L, rp.thigh_axis, rp
            )
            out = init._orthogonal(line[0] - (other[0] if other else neck), line[1])
            fw = init._orthogonal(seg.forward - (seg.forward @ out) * out, line[1])
            d = truth[hip_j] - knee
            hip.append(np.array([d @ line[1], d @ out, d @ fw]) / field.scale)
        for limb, side, (sh_j, el_j, _, _) in (
            (Limb.ARM_L, 1, init._ARM_JOINTS[Limb.ARM_L]),
            (Limb.ARM_R, -1, init._ARM_JOINTS[Limb.ARM_R]),
        ):
            d = truth[sh_j] - neck
            trunk_sh.append(np.array([d @ up, side * (d @ left), d @ fwd]) / head.scale)
            line, elbow, field = (
                init._axis_line(seg, limb, rp.upper_arm_axis, rp),
                placer.get(el_j),
                seg.limbs[limb],
            )
            if line is not None and elbow is not None and field is not None:
                out = init._orthogonal(side * left, line[1])
                fw = init._orthogonal(fwd - (fwd @ out) * out, line[1])
                d = truth[sh_j] - elbow
                shoulder.append(np.array([d @ line[1], d @ out, d @ fw]) / field.scale)
        hl, hr = placer.get(Joint.HIP_LEFT), placer.get(Joint.HIP_RIGHT)
        if hl is not None and hr is not None:
            d = truth[Joint.HIP_CENTER] - 0.5 * (hl + hr)
            hip_c.append(np.array([d @ up, d @ fwd]) / head.scale)

    def mean(rows: list) -> tuple[float, ...]:
        return tuple(round(float(x), 4) for x in np.mean(rows, axis=0))

    return dataclasses.replace(
        rp,
        hip_offset=mean(hip),  # type: ignore[arg-type]
        shoulder_offset=mean(shoulder),  # type: ignore[arg-type]
        shoulder_trunk_offset=mean(trunk_sh),  # type: ignore[arg-type]
        hip_center_offset=mean(hip_c),  # type: ignore[arg-type]
    )


# --- the leave-one-out protocol --------------------------------------------------------------


def _bias_line(bias: np.ndarray) -> str:
    return f"({bias[0] * 100:+5.1f} {bias[1] * 100:+5.1f} {bias[2] * 100:+5.1f})"


def print_protocol(label: str, scores: list[protocol.CellScore], seconds: float) -> None:
    """The per-cell table, the per-shape / per-motion means, the worst cell, the bias table."""
    print(f"\n=== {label} ===")
    placed = _placed(scores)
    print(
        f"  {'shape':22s} {'motion':13s} {'MPJPE':>6s} {'PCK2':>6s} {'PCK5':>6s} {'compl':>6s} "
        f"{'swaps':>5s} {'boneCV':>12s}  largest bias (x y z) cm"
    )
    for c in scores:
        worst = int(np.argmax(np.linalg.norm(c.bias, axis=1)))
        print(
            f"  {c.shape:22s} {c.motion:13s} {c.mpjpe * 100:6.2f} {c.pck_2cm * 100:6.1f} "
            f"{c.pck_5cm * 100:6.1f} {c.completeness * 100:6.1f} {c.swapped_frames:5d} "
            f"{np.mean(c.bone_cv) * 100:5.2f}/{np.max(c.bone_cv) * 100:5.2f}%  "
            f"{JOINT_NAMES[worst]} {_bias_line(c.bias[worst])}"
        )
    for key in ("shape", "motion"):
        print(f"\n  mean per held-out {key}:")
        for name in dict.fromkeys(getattr(c, key) for c in scores):
            group = [c for c in scores if getattr(c, key) == name]
            found = _placed(group) or group
            print(
                f"    {name:22s} MPJPE {np.mean([c.mpjpe for c in found]) * 100:5.2f} cm, "
                f"PCK@5cm {np.mean([c.pck_5cm for c in group]) * 100:5.1f} %, worst cell "
                f"{max(c.mpjpe for c in found) * 100:5.2f} cm"
            )
    worst_cell = max(placed, key=lambda c: c.mpjpe)
    bias = np.mean([c.bias for c in placed], axis=0)
    shapes = list(dict.fromkeys(c.shape for c in placed))
    shape_bias = np.array(
        [np.mean([c.bias for c in placed if c.shape == s], axis=0) for s in shapes]
    )
    cv = np.array([c.bone_cv for c in placed])
    print(
        f"\n  ALL {len(scores)} cells: MPJPE {np.mean([c.mpjpe for c in placed]) * 100:.2f} cm, "
        f"PCK@2cm {np.mean([c.pck_2cm for c in scores]) * 100:.1f} %, "
        f"PCK@5cm {np.mean([c.pck_5cm for c in scores]) * 100:.1f} %, "
        f"completeness {np.mean([c.completeness for c in scores]) * 100:.1f} %, "
        f"swapped frames {sum(c.swapped_frames for c in scores)}, "
        f"bone-length CV mean {cv.mean() * 100:.2f} % (worst bone of a cell "
        f"{cv.max() * 100:.2f} %), {seconds:.3f} s/frame"
    )
    print(
        f"  worst cell: {worst_cell.shape} / {worst_cell.motion}: "
        f"{worst_cell.mpjpe * 100:.2f} cm, PCK@5cm {worst_cell.pck_5cm * 100:.1f} %"
    )
    print(
        "\n  per-joint bias in the body frame (cm; x right hip -> left hip, y forward, z up): "
        "mean over all cells, |mean|, worst shape's |mean|, mean error"
    )
    for j in range(N_JOINTS):
        norms = np.linalg.norm(shape_bias[:, j], axis=1)
        k = int(np.argmax(norms))
        print(
            f"    {JOINT_NAMES[j]:16s} {_bias_line(bias[j])} "
            f"|{np.linalg.norm(bias[j]) * 100:4.1f}|  {shapes[k]:22s} |{norms[k] * 100:4.1f}|  "
            f"{np.mean([c.per_joint[j] for c in placed]) * 100:5.2f}"
        )
    print(f"  largest |mean bias| of any joint: {np.linalg.norm(bias, axis=1).max() * 100:.2f} cm")
    _rejected_line(scores)
    worst_cells_table(scores)


def _placed(scores: list[protocol.CellScore]) -> list[protocol.CellScore]:
    """The cells with at least one joint found: MPJPE, bias and bone CV are means over them
    (a cell whose every mesh was rejected has none); PCK and completeness count every cell."""
    return [c for c in scores if c.completeness > 0]


def _rejected_line(scores: list[protocol.CellScore]) -> None:
    rejected = [f"{c.shape} / {c.motion}" for c in scores if c.completeness == 0]
    if rejected:
        print(
            f"  cells with every mesh rejected (no joints; PCK 0, out of the MPJPE): "
            f"{', '.join(rejected)}"
        )


def worst_cells_table(scores: list[protocol.CellScore], count: int = 5) -> None:
    """Each joint's mean error (cm) in the ``count`` worst cells, and its bias vector there."""
    worst = sorted(_placed(scores), key=lambda c: -c.mpjpe)[:count]
    print(f"\n  per joint in the {count} worst cells: mean error cm (bias x y z, body frame)")
    print("    " + " " * 16 + " ".join(f"{c.shape[:14]:>14s}/{c.motion[:11]:11s}" for c in worst))
    for j in range(N_JOINTS):
        print(
            f"    {JOINT_NAMES[j]:16s}"
            + " ".join(f" {c.per_joint[j] * 100:5.2f} {_bias_line(c.bias[j]):19s}" for c in worst)
        )


SUMMARY_JOINTS = (
    Joint.SHOULDER_LEFT,
    Joint.SHOULDER_RIGHT,
    Joint.HIP_LEFT,
    Joint.HIP_RIGHT,
    Joint.HEAD,
)


def summary_line(label: str, scores: list[protocol.CellScore]) -> None:
    """One line per variant: MPJPE, worst cell, PCK, largest mean bias, and the shoulders',
    hips' and head's mean error / |mean bias| (cm)."""
    placed = _placed(scores)
    bias = np.mean([c.bias for c in placed], axis=0)
    norms = np.linalg.norm(bias, axis=1)
    worst = max(placed, key=lambda c: c.mpjpe)
    per_joint = np.mean([c.per_joint for c in placed], axis=0)
    cv = np.array([c.bone_cv for c in placed])
    joints = " ".join(
        f"{JOINT_NAMES[j]} {per_joint[j] * 100:.2f}/{norms[j] * 100:.1f}" for j in SUMMARY_JOINTS
    )
    print(
        f"  {label:34s} MPJPE {np.mean([c.mpjpe for c in placed]) * 100:.2f}  worst "
        f"{worst.mpjpe * 100:.2f} ({worst.shape}/{worst.motion})  PCK@2 "
        f"{np.mean([c.pck_2cm for c in scores]) * 100:.1f}  PCK@5 "
        f"{np.mean([c.pck_5cm for c in scores]) * 100:.1f}  max|bias| {norms.max() * 100:.2f} "
        f"({JOINT_NAMES[int(np.argmax(norms))]})  boneCV {cv.mean() * 100:.2f}/"
        f"{cv.max() * 100:.1f}%  swaps {sum(c.swapped_frames for c in scores)}  compl "
        f"{np.mean([c.completeness for c in scores]) * 100:.1f}\n"
        f"  {'':34s} {joints}"
    )


WITHOUT_BULK = "without the shoulder bulk"
"""``OWN_ARM_PLACEMENT`` as before issue 11's sixth round; the held-out shoulder-bulk fit
(``shoulder_bulk_protocol``) learns from its shoulders' errors"""

ROOT_PULL = "root pull"
ROOT_PULL_WITHOUT_BULK = "root pull without the shoulder bulk"

OWN_ARM_ALTERNATIVES = {
    "shoulders from the ring line": dataclasses.replace(
        init.OWN_ARM_PLACEMENT, shoulder_from_line=True
    ),
    "previous": dataclasses.replace(init.OWN_ARM_PLACEMENT, shoulder_source="auto"),
    WITHOUT_BULK: dataclasses.replace(init.OWN_ARM_PLACEMENT, shoulder_bulk=None),
    ROOT_PULL: init.ROOT_PULL_PLACEMENT,
    ROOT_PULL_WITHOUT_BULK: dataclasses.replace(init.ROOT_PULL_PLACEMENT, shoulder_bulk=None),
}
"""``OWN_ARM_PLACEMENT`` run beside itself for the before/after table: the shoulders offset
from the elbow's foot on the upper arm's ring line (tried, not kept), as before issue 11's
third round (webbed upper-arm rings sent the shoulders to the neck fallback), as before its
sixth round (no shoulder bulk), and with its eighth round's pull towards the arm's root ring
(``ROOT_PULL_PLACEMENT``, opt-in), with and without the bulk's shift"""


BULK_LABEL = "own arms, the shoulder bulk fitted per cell (held out)"
ROOT_PULL_BULK_LABEL = "root pull, the shoulder bulk fitted per cell (held out)"


def original_motions_line(label: str, scores: list[protocol.CellScore]) -> None:
    """``summary_line`` of the cells of the nine motions before the ninth round, when the
    run has others too (their fits also saw the new motions' cells)."""
    old = [c for c in scores if c.motion in protocol.ORIGINAL_MOTIONS]
    if old and len(old) < len(scores):
        above = sum(c.mpjpe > 0.02 for c in old)
        summary_line(f"{label}, the 9 earlier motions' cells ({above} > 2 cm)", old)
        new = [c for c in scores if c.motion not in protocol.ORIGINAL_MOTIONS]
        above = sum(c.mpjpe > 0.02 for c in new)
        summary_line(f"{label}, the new motions' cells ({above} > 2 cm)", new)


def protocol_main(
    cache: Path | None,
    fit_all: bool,
    n_frames: int,
    shapes: list[str] | None = None,
    motion_names: list[str] | None = None,
    own_arms: bool = False,
    alternatives: list[str] | None = None,
) -> None:
    """The protocol's tables; ``shapes`` / ``motion_names``: a subset of the bodies and
    motions (still scored leave-one-shape-and-motion-out within the subset; a cache is cut to
    it); ``own_arms``: ``OWN_ARM_PLACEMENT`` too, same meshes, same run; ``alternatives``:
    which of ``OWN_ARM_ALTERNATIVES`` (and the held-out shoulder-bulk rows) run beside it
    (None: all)."""
    motions = protocol.available_motions()
    if len(motions) < len(protocol.PROTOCOL_MOTIONS):
        print(f"no BVH data in {protocol.BVH_DIR}: the protocol runs the procedural actions only")
    chosen = list(OWN_ARM_ALTERNATIVES) if alternatives is None else alternatives
    if set(chosen) - set(OWN_ARM_ALTERNATIVES):
        unknown = set(chosen) - set(OWN_ARM_ALTERNATIVES)
        raise SystemExit(f"unknown own-arm alternatives: {', '.join(sorted(unknown))}")
    if motion_names is not None:
        unknown = set(motion_names) - {m.name for m in motions}
        if unknown:
            raise SystemExit(f"unknown protocol motions: {', '.join(sorted(unknown))}")
        motions = tuple(m for m in motions if m.name in motion_names)
    if shapes is not None and set(shapes) - set(protocol.PROTOCOL_SHAPES):
        unknown = set(shapes) - set(protocol.PROTOCOL_SHAPES)
        raise SystemExit(f"unknown protocol shapes: {', '.join(sorted(unknown))}")
    run = _cached_run(cache, shapes, motions, n_frames, init.InitialParams())
    arms = None
    if own_arms:
        arms = _cached_run(
            None if cache is None else cache.with_suffix(".own-arms.npz"),
            shapes,
            motions,
            n_frames,
            init.InitialParams(rings=init.OWN_ARM_PLACEMENT),
        )
    seconds = float(np.mean(run.seconds))
    print(
        f"{len(set(run.shape))} shapes x {len(set(run.motion))} motions, {len(run.cell)} frames "
        f"({n_frames} per cell at {run.fps:g} fps), clean meshes, final stage"
    )
    print_protocol(
        "ring placement and inside step, without the fitted correction",
        protocol.score_run(run, False),
        seconds,
    )
    shipped = protocol.score_run(run, True)
    print_protocol(
        "body-fit correction, fitted leave-one-shape-out and leave-one-motion-out (shipped)",
        shipped,
        seconds,
    )
    original_motions_line("default placement + body fit", shipped)
    print("\n=== what each step does (final stage, every cell held out by shape and motion) ===")
    for label, scores in (
        ("rings alone", protocol.score_run(run, False)),
        (
            "+ body fit, no steady bones",
            protocol.score_run(run, True, AdjustParams(steady_bones=None)),
        ),
        ("+ body fit, least squares (round 3)", protocol.score_run(run, True, robust=False)),
        ("+ body fit (shipped)", shipped),
        ("  + neck-anchored shoulders follow", protocol.score_run(run, True, follow_neck=True)),
    ):
        summary_line(label, scores)
    if arms is not None:
        print("\n=== OWN_ARM_PLACEMENT (a body's own surface), same meshes, same run ===")
        without_steady = AdjustParams(steady_bones=None)
        # the shipped SHOULDER_BULK was fitted on every cell: BULK_LABEL is its held-out row
        placed_runs = {"own arms (shipped)": arms}
        for label, rings in OWN_ARM_ALTERNATIVES.items():
            if label not in chosen:
                continue
            placed_runs[label] = _cached_run(
                None if cache is None else cache.with_suffix(f".{label.replace(' ', '-')}.npz"),
                shapes,
                motions,
                n_frames,
                init.InitialParams(rings=rings),
            )
        for label, suffix, without, rings in (
            (BULK_LABEL, ".shoulder-bulk.npz", WITHOUT_BULK, init.OWN_ARM_PLACEMENT),
            (
                ROOT_PULL_BULK_LABEL,
                ".root-pull-shoulder-bulk.npz",
                ROOT_PULL_WITHOUT_BULK,
                init.ROOT_PULL_PLACEMENT,
            ),
        ):
            if without not in chosen:
                continue
            bulk_cache = None if cache is None else cache.with_suffix(suffix)
            if bulk_cache is not None and bulk_cache.is_file():
                placed_runs[label] = protocol.ProtocolRun.load(bulk_cache).subset(
                    shapes, [m.name for m in motions]
                )
            else:
                placed_runs[label] = held_out_bulk_run(
                    placed_runs[without], shapes, motions, n_frames, rings
                )
                if bulk_cache is not None:
                    placed_runs[label].save(bulk_cache)
        for label, placed in placed_runs.items():
            summary_line(f"{label}: rings alone", protocol.score_run(placed, False))
            summary_line(
                f"{label}: + body fit, no steady bones",
                protocol.score_run(placed, True, without_steady),
            )
            summary_line(
                f"{label}: + least-squares fit (round 3)",
                protocol.score_run(placed, True, robust=False),
            )
            summary_line(
                f"{label}: + body fit without the trunk's pitch (round 6)",
                protocol.score_run(placed, True, pitch=False),
            )
            summary_line(f"{label}: + body fit", protocol.score_run(placed, True))
            original_motions_line(f"{label}: + body fit", protocol.score_run(placed, True))
        for label, placed in placed_runs.items():
            print_protocol(
                f"{label} + body fit, held out",
                protocol.score_run(placed, True),
                float(np.mean(placed.seconds)),
            )
        print(
            f"  time per frame: default {seconds:.3f} s, "
            + ", ".join(
                f"{label} {float(np.mean(p.seconds)):.3f} s "
                f"(ratio {float(np.mean(p.seconds)) / seconds:.2f})"
                for label, p in placed_runs.items()
            )
        )
    if fit_all:
        from stc_service.skeleton.body_fit import fit_correction

        print("\nfitted on every cell (DEFAULT_BODY_CORRECTION's form; not refit, see docs):")
        print(fit_correction(run.joints, run.features, run.truth))
        if arms is not None:
            print("\nfitted on every own-arm cell (the shipped SURFACE_BODY_CORRECTION):")
            print(fit_correction(arms.joints, arms.features, arms.truth))


def _cached_run(
    cache: Path | None,
    shapes: list[str] | None,
    motions: tuple[protocol.MotionSource, ...],
    n_frames: int,
    params: init.InitialParams,
) -> protocol.ProtocolRun:
    """The per-frame skeletons of the protocol, read from ``cache`` when it exists (cut to
    ``shapes`` and ``motions``)."""
    if cache is not None and cache.is_file():
        print(f"per-frame skeletons read from {cache}")
        return protocol.ProtocolRun.load(cache).subset(shapes, [m.name for m in motions])
    run = protocol.run_protocol(shapes=shapes, motions=motions, n_frames=n_frames, params=params)
    if cache is not None:
        run.save(cache)
    return run


TIMING_CELLS = (
    ("muscular-heavy-man", "walk"),
    ("muscular-heavy-man", "11_01 kick"),
    ("heavy-man", "11_01 kick"),
    ("heavy-man", "squat"),
    ("slim-woman", "10_03 kick"),
    ("slim-woman", "arm-stretch"),
)
"""The meshes ``--timing-against`` times: bodies and motions where the head's tip lies in the
face, where the skin folds, and ordinary ones"""

_TIMING_SNIPPET = """
import json, sys, time
sys.path.insert(0, sys.argv[1])
import numpy as np
from benchmarks import skeleton_protocol as protocol
from stc_service.skeleton.initial import SURFACE_PARAMS, initial_skeleton
motions = {m.name: m for m in protocol.PROTOCOL_MOTIONS}
seconds = []
for shape, motion in json.loads(sys.argv[2]):
    cell = protocol.make_cell(shape, motions[motion], n_frames=2, fps=30.0)
    for vertices in cell.vertices:
        started = time.process_time()
        initial_skeleton(vertices, cell.faces, SURFACE_PARAMS)
        seconds.append(time.process_time() - started)
print(json.dumps(seconds))
"""


def timing_against(tree: Path, rounds: int) -> None:
    """CPU seconds per frame of ``initial_skeleton`` (``SURFACE_PARAMS``) with this checkout
    and with the code in ``tree`` (an export of an earlier commit), on the same meshes
    (``TIMING_CELLS``, 2 frames each), in separate processes, alternated ``rounds`` times."""
    import json
    import subprocess

    here = Path(__file__).resolve().parents[1]
    cells = json.dumps(TIMING_CELLS)
    runs: dict[str, list[float]] = {"baseline": [], "this checkout": []}
    for _ in range(rounds):
        for label, root in (("baseline", tree.resolve()), ("this checkout", here)):
            out = subprocess.run(
                [sys.executable, "-c", _TIMING_SNIPPET, str(root), cells],
                capture_output=True,
                text=True,
                check=True,
                env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"},
            )
            runs[label].append(float(np.mean(json.loads(out.stdout.splitlines()[-1]))))
    base, now = (float(np.median(runs[k])) for k in ("baseline", "this checkout"))
    print(f"initial_skeleton, SURFACE_PARAMS, {2 * len(TIMING_CELLS)} meshes, {rounds} rounds:")
    for label, values in runs.items():
        print(f"  {label:14s} " + " ".join(f"{v:.3f}" for v in values) + " s/frame")
    print(f"  median {base:.3f} -> {now:.3f} s/frame, ratio {now / base:.2f} (limit 1.5)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--timing-against",
        type=Path,
        help="an export of an earlier commit (git archive): time the same meshes with both",
    )
    parser.add_argument("--timing-rounds", type=int, default=3, help="for --timing-against")
    parser.add_argument("--no-hull", action="store_true", help="skip visual-hull meshes")
    parser.add_argument("--no-timing", action="store_true", help="skip the 10k/30k/100k timing")
    parser.add_argument("--no-teasar", action="store_true", help="skip the TEASAR baseline")
    parser.add_argument("--timing-only", action="store_true", help="only the 10k/30k/100k timing")
    parser.add_argument("--calibrate", action="store_true", help="refit RingPlacement and print it")
    parser.add_argument("--protocol", action="store_true", help="leave-one-out protocol table")
    parser.add_argument("--protocol-cache", type=Path, help="npz of the per-frame skeletons")
    parser.add_argument("--protocol-frames", type=int, default=5, help="frames per cell")
    parser.add_argument("--fit-all", action="store_true", help="print the shipped correction")
    parser.add_argument("--protocol-shapes", help="comma-separated subset of the bodies")
    parser.add_argument("--protocol-motions", help="comma-separated subset of the motions")
    parser.add_argument(
        "--protocol-own-arms", action="store_true", help="OWN_ARM_PLACEMENT too, same run"
    )
    parser.add_argument(
        "--protocol-alternatives",
        help="comma-separated own-arm alternatives to run beside it ('none'; default all)",
    )
    args = parser.parse_args()
    if args.timing_against is not None:
        timing_against(args.timing_against, args.timing_rounds)
        return
    if args.protocol:
        protocol_main(
            args.protocol_cache,
            args.fit_all,
            args.protocol_frames,
            args.protocol_shapes.split(",") if args.protocol_shapes else None,
            args.protocol_motions.split(",") if args.protocol_motions else None,
            args.protocol_own_arms,
            None
            if args.protocol_alternatives is None
            else [a for a in args.protocol_alternatives.split(",") if a and a != "none"],
        )
        return
    shapes = list(BODY_SHAPES)
    data = frames(shapes)
    if args.calibrate:
        for train in (shapes[:2], shapes[2:]):
            fit_on = [d for d in data if d[0].split()[0] in train]
            segment = fit_scale_ratios(fit_on)
            rp = calibrate(fit_on, init.RingPlacement(), segment)
            test = [d for d in data if d[0].split()[0] not in train]
            evaluate(
                test,
                init.InitialParams(segment=segment, rings=rp),
                f"calibrated on {train}, tested on the other shapes",
            )
        segment = fit_scale_ratios(data)
        print(
            f"\nfitted on all shapes: SegmentParams(arm_per_head_hand="
            f"{segment.arm_per_head_hand}, leg_per_head_foot={segment.leg_per_head_foot})"
        )
        print(calibrate(data, init.RingPlacement(), segment))
        return
    teasar = not args.no_teasar and teasar_available()
    if not args.no_timing:
        bench_stages(data[0], teasar=teasar)
        if args.timing_only:
            return
    results = {
        "rings (clean)": evaluate(data, init.InitialParams(), "rings placement, clean bodies"),
        "paper (clean)": evaluate(
            data, init.InitialParams(placement="paper"), "paper placement, clean bodies"
        ),
    }
    if teasar:
        results["TEASAR* (clean)"] = evaluate_teasar(data, "TEASAR oracle, clean bodies")
    if not args.no_hull:
        hull_data = [d for d in data if d[0].split()[0] in ("default", "broad")]
        cache: dict[str, tuple[np.ndarray, np.ndarray]] = {}

        def hull(frame: Frame) -> tuple[np.ndarray, np.ndarray]:
            if frame[0] not in cache:
                cache[frame[0]] = visual_hull(frame[1], frame[2])
            return cache[frame[0]]

        results["rings (hull)"] = evaluate(
            hull_data, init.InitialParams(), "rings placement, visual hull", hull
        )
        results["paper (hull)"] = evaluate(
            hull_data, init.InitialParams(placement="paper"), "paper placement, visual hull", hull
        )
        if teasar:
            results["TEASAR* (hull)"] = evaluate_teasar(
                hull_data, "TEASAR oracle, visual hull", hull
            )
    joint_table(results)
    if teasar:
        print("  TEASAR* = oracle error: distance from each true joint to the nearest node")


if __name__ == "__main__":
    main()

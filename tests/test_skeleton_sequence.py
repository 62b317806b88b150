"""The STC skeleton core end to end, through the product's own tasks.

Posed MakeHuman meshes (drivers.sim: built-in actions and CMU BVH motions, four body
shapes) are written as PLY files, one per frame, and go through what ``stc skeleton
MESH_DIR`` runs: ``mesh_task`` per frame (read -> initial 20-joint skeleton) and
``sequence_task`` per sequence (left/right alignment -> temporal adjustment), which gives the
``initial``, ``aligned`` and ``final`` stages. Every stage is scored against the body's true
joints with ``stc_service.skeleton.metrics.evaluate``; the figures print with ``pytest -s``
and are repeated in the assertion messages.

Sequences are short (8-30 frames at 30 fps) to keep the suite fast. The initial skeleton's
constants were calibrated on still frames of the built-in actions outside every window
scored here (``benchmarks/bench_skeleton.py --calibrate``; checked below), the temporal
step's on synthetic stick figures (``benchmarks/bench_l0.py --calibrate``); the BVH motions
and the visual hulls are in neither calibration (docs/skeleton-method.md).
"""

from __future__ import annotations

import functools
import importlib.util
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from drivers.sim.actions import make_action
from drivers.sim.body import BODY_SHAPES, BodyModel, load_body_asset
from drivers.sim.bvh import bvh_motion
from drivers.sim.motion import Motion
from stc_service.export.ply import write_ply
from stc_service.jobs.outcome import FrameOutcome, points_from_array
from stc_service.jobs.params import PipelineParams
from stc_service.jobs.tasks import mesh_task, sequence_task
from stc_service.skeleton.initial import InitialParams
from stc_service.skeleton.metrics import EvalReport, evaluate, format_table
from stc_service.skeleton.sequence import SkeletonSequence
from stc_service.skeleton.temporal import AdjustParams
from tests.conftest import SHARED_DATA
from tests.hull_meshes import visual_hull
from tests.skeleton_synth import corrupt

FPS = 30.0
VARIANTS = {
    "default": PipelineParams(keep_meshes=False),
    # the paper's variant: patch-centroid placement, L0 with its ε/β parent term alone
    "paper": PipelineParams(
        keep_meshes=False,
        skeleton=InitialParams(placement="paper"),
        temporal=AdjustParams.paper(),
    ),
}

Mesh = tuple[np.ndarray, np.ndarray]  # vertices (V, 3) float m, faces (F, 3) int


@dataclass(frozen=True)
class SequenceSpec:
    """A simulated take: ``motion`` on body ``shape``, ``n_frames`` at 30 fps from
    ``start_s``; ``bvh`` names a CMU file in ../shared/data/bvh instead of a built-in action."""

    name: str
    shape: str
    motion: str
    start_s: float
    n_frames: int
    bvh: str = ""


ARM_STRETCH = SequenceSpec("arm-stretch/default", "default", "arm-stretch", 0.6, 16)
WALK = SequenceSpec("walk/tall-male", "tall-male", "walk", 0.4, 16)
SQUAT = SequenceSpec("squat/default", "default", "squat", 1.2, 16)
BVH_WALK = SequenceSpec("bvh-131_01-walk/short-slim", "short-slim", "", 4.6, 16, "131_01.bvh")
# the bottom of the squat on the broad body (pelvis 0.69 -> 0.63 m, knees bent 86-93 degrees)
SQUAT_BROAD = SequenceSpec("squat/broad", "broad", "squat", 1.2, 16)
# crouching (pelvis 0.68 -> 0.42 m) while facing -x, 90 degrees off the rig's facing: in
# frames 5-11 the feet give no forward direction, so left/right come from the alignment
BVH_TURN = SequenceSpec("bvh-131_01-turn/short-slim", "short-slim", "", 2.8, 12, "131_01.bvh")
# hands low in front (CMU 01_01, 22 s): in frames 3-4 the head's maximum lies in the open
# mouth, whose tip has no head girth, so the head is taken as the most central extremity
BVH_HANDS_LOW = SequenceSpec("bvh-01_01-hands-low/broad", "broad", "", 21.9, 12, "01_01.bvh")
MAIN_SPECS = (ARM_STRETCH, WALK, SQUAT, BVH_WALK, SQUAT_BROAD, BVH_TURN, BVH_HANDS_LOW)

HULL_SPECS = (
    SequenceSpec("arm-stretch/default", "default", "arm-stretch", 0.0, 8),
    SequenceSpec("walk/default", "default", "walk", 0.4, 8),
    SequenceSpec("walk/tall-male", "tall-male", "walk", 0.4, 8),
)

CORRUPTED_SPEC = SequenceSpec("walk/default (30 frames)", "default", "walk", 0.2, 30)


# --- takes and runs -----------------------------------------------------------------------


@dataclass(frozen=True)
class Take:
    """Meshes and true joints of one simulated take; truth : (T, 20, 3) float, metres."""

    spec: SequenceSpec
    meshes: tuple[Mesh, ...]
    truth: np.ndarray


@dataclass(frozen=True)
class Run:
    """One take through the product: the per-frame outcomes, the three stages, their scores."""

    name: str
    outcomes: tuple[FrameOutcome, ...]
    stages: dict[str, SkeletonSequence]
    reports: dict[str, EvalReport]

    def summary(self, stages: Sequence[str] = ("initial", "aligned", "final")) -> str:
        return "\n".join(f"{self.name} [{s}]: {figures(self.reports[s])}" for s in stages)

    def describe(self) -> str:
        return f"{self.summary()}\nfinal stage, per joint:\n{format_table(self.reports['final'])}"


def figures(r: EvalReport) -> str:
    return (
        f"MPJPE {100 * r.mpjpe:.2f} cm, PCK@5cm {100 * r.pck_5cm:.1f} %, "
        f"PCK@10cm {100 * r.pck_10cm:.1f} %, completeness {100 * r.completeness:.1f} %, "
        f"swaps arms/legs {100 * r.swap_rate_arms:.0f}/{100 * r.swap_rate_legs:.0f} %, "
        f"accel error {r.accel_error:.2f} m/s²"
    )


@functools.cache
def _body(shape: str) -> BodyModel:
    return BodyModel(load_body_asset(), BODY_SHAPES[shape])


def _motion(spec: SequenceSpec, body: BodyModel) -> Motion:
    if not spec.bvh:
        return make_action(spec.motion, body)
    path = SHARED_DATA / "bvh" / spec.bvh
    if not path.is_file():
        pytest.skip(f"CMU BVH file not present at {path} (only in the team checkout)")
    return bvh_motion(path, body)


@functools.cache
def take(spec: SequenceSpec) -> Take:
    """The posed body at spec.start_s + k / FPS for k < spec.n_frames."""
    body = _body(spec.shape)
    motion = _motion(spec, body)
    meshes, truth = [], []
    for k in range(spec.n_frames):
        posed = body.pose(motion.pose_at(spec.start_s + k / FPS))
        meshes.append((posed.vertices.astype(np.float64), posed.faces.astype(np.int64)))
        truth.append(posed.joints)
    return Take(spec, tuple(meshes), np.stack(truth))


@functools.cache
def hull_take(spec: SequenceSpec) -> Take:
    """The same take with every mesh replaced by its visual hull (1 cm voxels, 49 views)."""
    clean = take(spec)
    return replace(clean, meshes=tuple(visual_hull(v, f) for v, f in clean.meshes))


def frame_outcomes(
    meshes: dict[int, Mesh], params: PipelineParams = VARIANTS["default"]
) -> dict[int, FrameOutcome]:
    """Each mesh (by frame index) written as ``<k:06d>.ply`` and run through ``mesh_task``."""
    with tempfile.TemporaryDirectory(prefix="stc-seq-") as work:
        folder = Path(work)
        outcomes = {}
        for k, (vertices, faces) in meshes.items():
            path = folder / f"{k:06d}.ply"
            write_ply(path, vertices, faces)
            outcomes[k] = mesh_task(str(path), k, str(folder / "out"), params)
    return outcomes


def run_sequence(
    name: str,
    outcomes: Sequence[FrameOutcome],
    truth: np.ndarray,
    params: PipelineParams = VARIANTS["default"],
) -> Run:
    """``sequence_task`` on the outcomes, every stage scored against truth (T, 20, 3)."""
    stages = sequence_task(list(outcomes), FPS, params)
    reports = {stage: evaluate(seq.joints, truth, FPS) for stage, seq in stages.items()}
    return Run(name, tuple(outcomes), stages, reports)


@functools.cache
def clean_run(spec: SequenceSpec, variant: str = "default") -> Run:
    tk = take(spec)
    params = VARIANTS[variant]
    outcomes = frame_outcomes(dict(enumerate(tk.meshes)), params)
    return run_sequence(f"{spec.name} ({variant})", list(outcomes.values()), tk.truth, params)


@functools.cache
def hull_run(spec: SequenceSpec) -> Run:
    tk = hull_take(spec)
    outcomes = frame_outcomes(dict(enumerate(tk.meshes)))
    return run_sequence(f"hull {spec.name}", list(outcomes.values()), tk.truth)


# --- 1, 3: clean mesh sequences -----------------------------------------------------------


@pytest.mark.parametrize("spec", MAIN_SPECS, ids=lambda s: s.name)
def test_final_stage_on_clean_mesh_sequences(spec: SequenceSpec) -> None:
    result = clean_run(spec)
    final, text = result.reports["final"], result.describe()
    print(f"\n{text}")
    assert np.isfinite(result.stages["final"].joints).all(), text  # 20 joints in every frame
    assert final.completeness == 1.0, text
    assert final.swap_rate_arms == 0.0 and final.swap_rate_legs == 0.0, text
    assert final.mpjpe <= 0.025, text
    assert final.pck_5cm >= 0.95, text


@pytest.mark.parametrize("spec", MAIN_SPECS, ids=lambda s: s.name)
def test_final_never_worse_than_initial_on_clean_sequences(spec: SequenceSpec) -> None:
    result = clean_run(spec)
    initial, final = result.reports["initial"], result.reports["final"]
    text = result.summary(("initial", "final"))
    print(f"\n{text}")
    assert initial.completeness == 1.0, text  # same joints scored at both stages
    assert final.mpjpe <= initial.mpjpe + 1e-6, text
    # the steady-bone pass moves a slipping bone's ends by up to 1 mm on clean input: on
    # arm-stretch/default that costs 0.0017 m/s² since issue 11's fourth round (initial 0.1118
    # -> final 0.1135; before it 0.1278 -> 0.1274, docs/skeleton-method.md)
    assert final.accel_error <= initial.accel_error + 2e-3, text


# --- 2: webbed meshes (visual hulls) ------------------------------------------------------


@pytest.mark.parametrize("spec", HULL_SPECS, ids=lambda s: s.name)
def test_final_stage_on_visual_hull_sequences(spec: SequenceSpec) -> None:
    result = hull_run(spec)
    final, text = result.reports["final"], result.describe()
    flagged = [(o.index, o.problems) for o in result.outcomes if o.problems]
    print(f"\n{text}\nflagged frames: {flagged}")
    assert final.completeness == 1.0, text
    assert final.swap_rate_arms == 0.0 and final.swap_rate_legs == 0.0, text
    assert final.mpjpe <= 0.04, text
    assert final.pck_5cm >= 0.80, text


# --- 4: corrupted sequences ---------------------------------------------------------------


def broken_mesh(
    vertices: np.ndarray, faces: np.ndarray, kind: str, rng: np.random.Generator
) -> Mesh:
    """A damaged copy: ``scrambled`` = half the faces removed and the vertex positions
    permuted; ``nan`` = one vertex NaN."""
    if kind == "scrambled":
        kept = faces[rng.permutation(len(faces))[: len(faces) // 2]]
        return vertices[rng.permutation(len(vertices))], kept
    damaged = vertices.copy()
    damaged[rng.integers(len(damaged))] = np.nan
    return damaged, faces


@dataclass(frozen=True)
class CorruptedTake:
    outcomes: tuple[FrameOutcome, ...]
    swapped: np.ndarray  # (T, 2) bool, arms / legs exchanged
    missing: np.ndarray  # (T,) bool
    broken_frame: int


def corrupt_take(
    clean: Sequence[FrameOutcome], tk: Take, broken_kind: str, rng: np.random.Generator
) -> CorruptedTake:
    """The clean per-frame outcomes with 1 cm per-axis noise on their joints, 10 % of the
    frames with arms or legs swapped, 5 % missing (failed, as a lost frame set reports), and
    one frame re-run through ``mesh_task`` on a broken mesh."""
    initial = np.stack([o.joints_array() for o in clean])
    bad = corrupt(initial, rng, noise_sigma=0.01, swap_fraction=0.1, missing_fraction=0.05)
    untouched = np.flatnonzero(~bad.missing & ~bad.swapped.any(axis=1))
    broken_frame = int(rng.choice(untouched))
    outcomes = []
    for k, o in enumerate(clean):
        if bad.missing[k]:
            outcomes.append(
                FrameOutcome.failure(k, "read", "frame set missing: no images", {}, "local")
            )
        elif k != broken_frame:
            outcomes.append(replace(o, joints=points_from_array(bad.joints[k])))
    v, f = broken_mesh(*tk.meshes[broken_frame], broken_kind, rng)
    outcomes.append(frame_outcomes({broken_frame: (v, f)})[broken_frame])
    return CorruptedTake(tuple(outcomes), bad.swapped, bad.missing, broken_frame)


@pytest.mark.parametrize(("seed", "broken_kind"), [(0, "scrambled"), (1, "nan"), (2, "scrambled")])
def test_corrupted_sequence_is_repaired_and_the_broken_frame_reported(
    seed: int, broken_kind: str
) -> None:
    tk = take(CORRUPTED_SPEC)
    clean = clean_run(CORRUPTED_SPEC)
    bad = corrupt_take(clean.outcomes, tk, broken_kind, np.random.default_rng(seed))
    result = run_sequence(f"corrupted {CORRUPTED_SPEC.name} seed {seed}", bad.outcomes, tk.truth)
    initial, final = result.reports["initial"], result.reports["final"]
    broken = next(o for o in bad.outcomes if o.index == bad.broken_frame)
    reported = dict(result.stages["final"].problems)
    text = (
        f"{clean.summary(('final',))}\n{result.summary()}\n"
        f"swapped frames {np.flatnonzero(bad.swapped.any(axis=1)).tolist()}, missing "
        f"{np.flatnonzero(bad.missing).tolist()}, broken frame {bad.broken_frame} "
        f"({broken_kind}): {reported.get(bad.broken_frame)!r}\n"
        f"MPJPE final / clean final {final.mpjpe / clean.reports['final'].mpjpe:.2f}, "
        f"accel error initial / final {initial.accel_error / final.accel_error:.1f}"
    )
    print(f"\n{text}")
    assert bad.swapped.any(axis=1).sum() == 3 and bad.missing.sum() == 2
    # the broken frame was rejected or flagged, with its reason carried to the result
    assert not broken.ok or broken.problems, text
    assert reported.get(bad.broken_frame), text
    assert np.isfinite(result.stages["final"].joints).all(), text
    assert final.completeness == 1.0, text
    assert final.swap_rate_arms == 0.0 and final.swap_rate_legs == 0.0, text
    assert final.mpjpe <= 1.5 * clean.reports["final"].mpjpe, text
    assert initial.accel_error >= 3.0 * final.accel_error, text


# --- calibration held out --------------------------------------------------------------


def _calibration_times() -> dict[str, tuple[float, ...]]:
    path = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_skeleton.py"
    spec = importlib.util.spec_from_file_location("bench_skeleton", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return dict(module.CALIBRATION_TIMES)


def test_no_calibration_frame_lies_in_a_tested_window() -> None:
    times = _calibration_times()
    margin = 0.1  # seconds: not even a neighbouring frame
    for spec in (*MAIN_SPECS, *HULL_SPECS, CORRUPTED_SPEC):
        if spec.bvh:
            continue  # no BVH motion is calibrated on
        end = spec.start_s + (spec.n_frames - 1) / FPS
        inside = [t for t in times[spec.motion] if spec.start_s - margin <= t <= end + margin]
        assert not inside, f"{spec.name}: calibration frames at {inside} s in {spec.start_s}-{end}"


# --- 5: the paper's variant beside the default --------------------------------------------


@pytest.mark.parametrize("spec", MAIN_SPECS, ids=lambda s: s.name)
def test_paper_variant_runs_beside_the_default(spec: SequenceSpec) -> None:
    default, paper = clean_run(spec, "default"), clean_run(spec, "paper")
    print(f"\n{default.summary(('initial', 'final'))}\n{paper.summary(('initial', 'final'))}")
    joints = paper.stages["final"].joints
    assert joints.shape == (spec.n_frames, 20, 3)
    assert np.isfinite(joints).all(), paper.summary()
    assert all(o.ok for o in paper.outcomes), [o.error for o in paper.outcomes if not o.ok]


# --- 6: bad input inside a sequence -------------------------------------------------------


def _o3d_mesh(kind: str) -> Mesh:
    import open3d as o3d

    mesh: Any  # open3d's stubs type subdivide_midpoint as returning a Geometry3D
    if kind == "sphere":
        mesh = o3d.geometry.TriangleMesh.create_sphere(0.5, 40).translate((0.0, 0.0, 1.0))
    else:
        mesh = o3d.geometry.TriangleMesh.create_box(0.5, 0.3, 1.7).subdivide_midpoint(4)
    return np.asarray(mesh.vertices), np.asarray(mesh.triangles)


BAD_FRAMES = {2: "empty", 5: "nan", 8: "no faces", 11: "sphere", 14: "box"}
"""Frame index -> what replaces the body mesh in that frame."""
BAD_REASONS = {
    "empty": "no triangles",
    "nan": "NaN",
    "no faces": "no triangles",
    "sphere": "persistent extremities",
    "box": "persistent extremities",
}


def _bad_mesh(kind: str, vertices: np.ndarray, faces: np.ndarray) -> Mesh:
    if kind == "empty":
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    if kind == "nan":
        damaged = vertices.copy()
        damaged[100] = np.nan
        return damaged, faces
    if kind == "no faces":
        return vertices, np.zeros((0, 3), dtype=np.int64)
    return _o3d_mesh(kind)


def test_bad_frames_inside_a_sequence_are_rejected_and_the_sequence_goes_on() -> None:
    tk = take(ARM_STRETCH)
    clean = clean_run(ARM_STRETCH)
    bad = frame_outcomes({k: _bad_mesh(kind, *tk.meshes[k]) for k, kind in BAD_FRAMES.items()})
    outcomes = [bad.get(o.index, o) for o in clean.outcomes]
    result = run_sequence("arm-stretch with 5 bad frames", outcomes, tk.truth)
    reported = dict(result.stages["final"].problems)
    final = result.reports["final"]
    text = f"{clean.summary(('final',))}\n{result.summary()}\nreported: {reported}"
    print(f"\n{text}")
    for k, kind in BAD_FRAMES.items():
        assert not bad[k].ok, (kind, bad[k])
        assert bad[k].stage in ("read", "skeleton"), (kind, bad[k])
        assert BAD_REASONS[kind] in reported[k], (kind, reported[k])
    assert set(reported) == set(BAD_FRAMES), text
    assert np.isfinite(result.stages["final"].joints).all(), text
    assert final.completeness == 1.0 and final.swap_rate_arms == 0.0, text
    assert final.mpjpe <= 0.025, text

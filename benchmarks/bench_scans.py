"""The skeleton on the real captured people of ../shared/data/scans: truth-free figures and
pictures.

    python benchmarks/bench_scans.py                 # every frame of both takes
    python benchmarks/bench_scans.py --step 4        # every 4th frame (faster, fewer checks)
    python benchmarks/bench_scans.py --pictures docs # also draw skeleton over surface

With ``--step`` above 1 the temporal step sees jumps between the kept frames, not motion, and
moves limb joints (the figures say so); the pictures then show the per-frame skeletons.

Per take: seconds per frame, completeness, left/right flips from frame to frame, frames with a
hip or shoulder nearer the other limb's root than its own, joints outside the surface, and
the bone-length coefficient of variation (``tests/scan_checks.py`` says how each is
measured).  The scans have no joint truth; the pictures are the check of the rest.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from benchmarks.skeleton_protocol import final_stage  # noqa: E402
from stc_service.skeleton.initial import SURFACE_PARAMS, initial_skeleton  # noqa: E402
from stc_service.skeleton.joints import BONES, JOINT_NAMES, LEFT_ARM, LEFT_LEG  # noqa: E402
from tests import scan_checks  # noqa: E402

SCANS = REPO.parent / "shared" / "data" / "scans"
LEFT = {int(j) for j in (*LEFT_ARM, *LEFT_LEG)}


def run_take(name: str, step: int) -> dict[str, object]:
    vertices, faces = scan_checks.read_scan(SCANS / f"{name}.npz")
    vertices = vertices[::step]
    joints, confidence, wrong, seconds = [], [], 0, []
    for v in vertices:
        started = time.perf_counter()
        sk = initial_skeleton(v, faces, SURFACE_PARAMS)  # what an imported surface gets
        seconds.append(time.perf_counter() - started)
        joints.append(sk.joints)
        confidence.append(sk.confidence)
        wrong += bool(scan_checks.wrong_side(sk.joints, v, sk.labels))
    initial = np.array(joints)
    final = final_stage(initial, np.array(confidence))
    inside = np.array(
        [scan_checks.inside_surface(j, v, faces) for j, v in zip(final, vertices, strict=True)]
    )
    cv = scan_checks.bone_length_cv(final)
    outside = {
        JOINT_NAMES[j]: int((~inside[:, j]).sum()) for j in range(20) if not inside[:, j].all()
    }
    print(
        f"{name}: {len(vertices)} frames (every {step}), {np.mean(seconds):.2f} s/frame, "
        f"completeness {np.isfinite(final).all(axis=2).mean() * 100:.1f} %, "
        f"flips {int(scan_checks.flip_frames(final).sum())}, wrong-side frames {wrong}, "
        f"joints outside {outside or 'none'}, bone-length CV mean {cv.mean() * 100:.2f} % "
        f"max {cv.max() * 100:.2f} %"
    )
    # with frames skipped the temporal step sees jumps, not motion: draw the per-frame skeleton
    return {"vertices": vertices, "faces": faces, "joints": final if step == 1 else initial}


def draw(name: str, take: dict[str, object], folder: Path, n_views: int = 4) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    vertices = np.asarray(take["vertices"])
    joints = np.asarray(take["joints"])
    frames = np.linspace(0, len(vertices) - 1, n_views).astype(int)
    fig, axes = plt.subplots(2, n_views, figsize=(3 * n_views, 7))
    for column, k in enumerate(frames):
        for row, (a, b, label) in enumerate(((0, 2, "front (x, z)"), (1, 2, "side (y, z)"))):
            ax = axes[row, column]
            ax.scatter(vertices[k, ::3, a], vertices[k, ::3, b], s=0.2, c="0.75")
            for parent, child in BONES:
                colour = "tab:blue" if child in LEFT else "tab:red"
                if child not in LEFT and child not in {int(j) + 8 for j in LEFT_ARM} and child < 4:
                    colour = "k"
                ax.plot(
                    joints[k, [parent, child], a], joints[k, [parent, child], b], c=colour, lw=1.5
                )
            ax.scatter(joints[k, :, a], joints[k, :, b], s=6, c="k", zorder=3)
            ax.set_aspect("equal")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"frame {k}, {label}", fontsize=8)
    fig.suptitle(f"{name}: skeleton over the surface (blue: subject's left, red: right)")
    fig.tight_layout()
    path = folder / f"skeleton-scan-{name}.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--step", type=int, default=1, help="use every STEP-th frame")
    parser.add_argument("--pictures", type=Path, help="folder for the skeleton-over-surface PNGs")
    args = parser.parse_args()
    if not SCANS.is_dir():
        print(f"no scans at {SCANS}: nothing to run (real data, only in the team checkout)")
        return
    for name in ("pdance", "pjump"):
        take = run_take(name, args.step)
        if args.pictures is not None:
            print(f"  picture: {draw(name, take, args.pictures)}")


if __name__ == "__main__":
    main()

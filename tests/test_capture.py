"""stc capture: the recorded capture directory, ground truth, replay, interruption, faults."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
import pytest

from drivers.config import dump_rig
from drivers.registry import RigOptions
from drivers.replay.camera import replay_rig_config
from drivers.rig import Rig
from drivers.sim.faults import FaultConfig
from drivers.sim.scene import SimOptions
from stc_service.capture.session import run_capture
from stc_service.capture.writer import CaptureWriter
from stc_service.cli import main
from stc_service.export.skeleton_json import read_skeleton
from tests.rigs import small_sim_rig


def _capture(out: Path, n: int, faults: FaultConfig | None = None, stop_after: int | None = None):  # type: ignore[no-untyped-def]
    config = small_sim_rig(n_cameras=4, scale=0.0625)
    options = RigOptions(backend_options={"sim": SimOptions(faults=faults or FaultConfig())})
    writer = CaptureWriter(out, config, fps=15, frames_planned=n, action="arm-stretch")
    stop = threading.Event()

    def progress(p):  # type: ignore[no-untyped-def]
        if stop_after is not None and p.frames_done >= stop_after:
            stop.set()

    with Rig.from_config(config, options) as rig:
        return config, run_capture(rig, writer, n, 15, on_progress=progress, stop=stop)


def test_capture_directory_layout_and_ground_truth(tmp_path: Path) -> None:
    config, summary = _capture(tmp_path / "cap", 3)
    root = tmp_path / "cap"
    meta = json.loads((root / "capture.json").read_text())
    assert summary.status == "complete" and meta["status"] == "complete"
    assert meta["frame_count"] == 3 and meta["fps"] == 15
    for k in range(3):
        files = sorted(p.name for p in (root / "frames" / f"{k:06d}").iterdir())
        assert files == sorted(f"{c}.png" for c in config.camera_ids)
        assert (root / "meshes" / f"{k:06d}.ply").is_file()
    assert sorted(p.stem for p in (root / "background").iterdir()) == sorted(config.camera_ids)
    truth = read_skeleton(root / "ground_truth.json")
    assert truth.stage == "truth" and truth.joints.shape == (3, 20, 3)
    assert np.isfinite(truth.joints).all()
    # the standing body's head is 1.4-1.9 m above the floor
    assert 1.4 < truth.joints[0, 3, 2] < 1.9
    assert not list((root / "frames").glob(".staging-*"))


def test_replay_yields_identical_frame_sets(tmp_path: Path) -> None:
    root = tmp_path / "cap"
    faults = FaultConfig(disconnect_at={small_sim_rig(4, 0.0625).cameras[2].id: 2})
    config, _ = _capture(root, 3, faults)
    live_meta = json.loads((root / "capture.json").read_text())
    replay = replay_rig_config(root)
    with Rig.from_config(replay, RigOptions(replay_dir=root)) as rig:
        sets = list(rig.capture(3, fps=1000))
        plates = rig.clean_plates()
    assert sorted(plates) == sorted(config.camera_ids)
    for s, entry in zip(sets, live_meta["frames"], strict=True):
        assert s.trigger_index == entry["index"]
        assert list(s.missing) == entry["missing"]
        assert {c: f.timestamp_ns for c, f in s.frames.items()} == entry["timestamps_ns"]
        for cam, frame in s.frames.items():
            from drivers.recording import read_image

            on_disk = read_image(root / "frames" / f"{s.trigger_index:06d}" / f"{cam}.png")
            assert np.array_equal(frame.image, on_disk)


def test_faults_appear_in_capture_json(tmp_path: Path) -> None:
    cams = small_sim_rig(4, 0.0625).cameras
    faults = FaultConfig(disconnect_at={cams[1].id: 1}, timestamp_skew_ns={cams[0].id: 3_000_000})
    _, summary = _capture(tmp_path / "cap", 3, faults)
    meta = json.loads((tmp_path / "cap" / "capture.json").read_text())
    assert meta["missing_views"] == {cams[1].id: 2}
    assert [f["missing"] for f in meta["frames"]] == [[], [cams[1].id], [cams[1].id]]
    assert meta["flagged_frames"] == [0, 1, 2]
    assert summary.complete_frame_sets == 1


def test_interrupted_capture_keeps_complete_frame_sets(tmp_path: Path) -> None:
    _, summary = _capture(tmp_path / "cap", 6, stop_after=2)
    meta = json.loads((tmp_path / "cap" / "capture.json").read_text())
    assert summary.status == "interrupted" and meta["status"] == "interrupted"
    assert meta["stopped_at"] == 2 and meta["frame_count"] == 2
    assert sorted(p.name for p in (tmp_path / "cap" / "frames").iterdir()) == ["000000", "000001"]


def test_cli_capture_and_its_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rig_path = tmp_path / "rig.yaml"
    dump_rig(small_sim_rig(3, 0.0625), rig_path)
    out = tmp_path / "cli"
    args = ["capture", "--rig", str(rig_path), "--frames", "2", "--scale", "1", "-o", str(out)]
    assert main([*args, "--no-progress"]) == 0
    assert "capture complete: 2/2 frame sets" in capsys.readouterr().out
    assert main([*args, "--no-progress"]) == 2
    assert "already holds a capture" in capsys.readouterr().err
    assert main([*args[:-2], "-o", str(tmp_path / "x"), "--action", "moonwalk"]) == 2
    assert "unknown action 'moonwalk'" in capsys.readouterr().err
    assert main(["capture", "--rig", str(tmp_path / "nope.yaml"), "-o", str(tmp_path / "y")]) == 2
    assert "no such rig config" in capsys.readouterr().err
    assert not (tmp_path / "x").exists() or not (tmp_path / "x" / "capture.json").exists()

"""Calibration interchange: COLMAP, OpenCV and Pose2Sim files reproduce the same cameras, and
independent readers (pycolmap, cv2.FileStorage, tomllib) see what we meant to write."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import tomllib

from drivers.config import RigConfig, load_rig
from stc_service.calibration.errors import InterchangeError
from stc_service.calibration.interchange import (
    export_calibration,
    export_colmap,
    export_opencv,
    export_toml,
    import_calibration,
    import_colmap,
    import_opencv,
    import_toml,
    max_difference,
)
from stc_service.calibration.rigio import model_from_config
from tests.rigs import SIM_50


@pytest.fixture(scope="module")
def rig() -> RigConfig:
    full = load_rig(SIM_50, render_scale=0.25)
    cameras = list(full.cameras[::9])
    # one lens with k3 exercises COLMAP's FULL_OPENCV and the 5-term TOML
    dist = list(cameras[1].dist)
    dist[4] = -0.004
    cameras[1] = cameras[1].model_copy(update={"dist": tuple(dist)})
    return full.model_copy(update={"cameras": tuple(cameras)})


def _assert_same(a: RigConfig, b: RigConfig) -> None:
    assert [c.id for c in a.cameras] == [c.id for c in b.cameras]
    assert all(
        (x.width, x.height) == (y.width, y.height)
        for x, y in zip(a.cameras, b.cameras, strict=True)
    )
    diff = max_difference(a, b)
    assert diff["K"] < 1e-9 and diff["dist"] < 1e-12
    assert diff["R"] < 1e-9 and diff["t"] < 1e-9 and diff["center"] < 1e-9


@pytest.mark.parametrize("fmt", ["colmap", "opencv-yaml", "opencv-json", "toml"])
def test_round_trip_reproduces_the_cameras(rig: RigConfig, tmp_path: Path, fmt: str) -> None:
    target = {
        "colmap": tmp_path / "sparse",
        "opencv-yaml": tmp_path / "cameras.yaml",
        "opencv-json": tmp_path / "cameras.json",
        "toml": tmp_path / "Calib.toml",
    }[fmt]
    export_calibration(rig, target)
    back = import_calibration(target, template=rig)
    _assert_same(rig, back)
    assert [c.backend for c in back.cameras] == [c.backend for c in rig.cameras]
    plain = import_calibration(target)
    assert {c.backend for c in plain.cameras} == {"replay"}


def test_pycolmap_reads_our_model_and_projects_like_we_do(rig: RigConfig, tmp_path: Path) -> None:
    import pycolmap

    export_colmap(rig, tmp_path)
    model = pycolmap.Reconstruction()
    model.read_text(str(tmp_path))
    assert model.num_images() == len(rig.cameras)
    rng = np.random.default_rng(0)
    points = rng.uniform([-0.8, -0.8, 0.2], [0.8, 0.8, 2.0], (20, 3))
    for image in model.images.values():
        cam = rig.camera(Path(image.name).stem)
        ours = model_from_config(cam).project(points)
        pose = image.cam_from_world
        rigid = pose() if callable(pose) else pose
        in_cam = points @ np.asarray(rigid.rotation.matrix()).T + np.asarray(rigid.translation)
        theirs = np.array([image.camera.img_from_cam(p) for p in in_cam])
        # COLMAP's image origin is the top-left pixel's corner, OpenCV's its centre
        np.testing.assert_allclose(theirs - 0.5, ours, atol=1e-6)


def test_model_written_by_pycolmap_imports_to_the_same_cameras(
    rig: RigConfig, tmp_path: Path
) -> None:
    import pycolmap

    model = pycolmap.Reconstruction()
    for k, cam in enumerate(rig.cameras, start=1):
        K, d = cam.K_array, cam.dist_array
        params = [K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5, *d[:4]]
        name = "OPENCV"
        if d[4] != 0:
            name, params = "FULL_OPENCV", [*params, d[4], 0.0, 0.0, 0.0]
        camera = pycolmap.Camera.create_from_model_name(k, name, 1.0, cam.width, cam.height)
        camera.params = params
        model.add_camera_with_trivial_rig(camera)
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(cam.R_array), cam.t_array)
        image = pycolmap.Image(name=f"{cam.id}.png", camera_id=k, image_id=k)
        model.add_image_with_trivial_frame(image, pose)
    model.write_text(str(tmp_path))
    back = import_colmap(tmp_path, template=rig)
    _assert_same(rig, back)


def test_opencv_file_is_plain_filestorage(rig: RigConfig, tmp_path: Path) -> None:
    path = export_opencv(rig, tmp_path / "rig.yml")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        cams = fs.getNode("cameras")
        assert cams.size() == len(rig.cameras)
        first = cams.at(0)
        assert first.getNode("camera_id").string() == rig.cameras[0].id
        np.testing.assert_array_equal(first.getNode("camera_matrix").mat(), rig.cameras[0].K_array)
        np.testing.assert_array_equal(first.getNode("R").mat(), rig.cameras[0].R_array)
    finally:
        fs.release()


def test_opencv_folder_of_single_camera_files(rig: RigConfig, tmp_path: Path) -> None:
    folder = tmp_path / "intrinsics"
    folder.mkdir()
    for cam in rig.cameras:
        fs = cv2.FileStorage(str(folder / f"{cam.id}.yaml"), cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", cam.width)
        fs.write("image_height", cam.height)
        fs.write("camera_matrix", cam.K_array)
        fs.write("distortion_coefficients", cam.dist_array)
        rvec, _ = cv2.Rodrigues(cam.R_array)
        fs.write("rvec", rvec)
        fs.write("tvec", cam.t_array)
        fs.release()
    back = import_opencv(folder)
    assert [c.id for c in back.cameras] == sorted(c.id for c in rig.cameras)
    for cam in back.cameras:
        ref = rig.camera(cam.id)
        np.testing.assert_allclose(cam.R_array, ref.R_array, atol=1e-9)
        np.testing.assert_allclose(cam.center, ref.center, atol=1e-9)


def test_toml_has_pose2sims_layout(rig: RigConfig, tmp_path: Path) -> None:
    path = export_toml(rig, tmp_path / "Calib.toml")
    data = tomllib.loads(path.read_text())
    cam = rig.cameras[0]
    table = data[cam.id]
    assert table["name"] == cam.id and table["fisheye"] is False
    assert table["size"] == [cam.width, cam.height]
    assert len(table["distortions"]) == 4
    assert len(data[rig.cameras[1].id]["distortions"]) == 5  # the k3 lens
    R, _ = cv2.Rodrigues(np.array(table["rotation"]))
    np.testing.assert_allclose(R, cam.R_array, atol=1e-9)
    np.testing.assert_allclose(table["translation"], cam.t_array)
    assert "metadata" in data


@pytest.mark.parametrize(
    ("name", "text", "reader", "message"),
    [
        ("Calib.toml", "[cam00]\nname = 'cam00'\n", import_toml, "missing or malformed"),
        ("Calib.toml", "not = [toml", import_toml, "not valid TOML"),
        ("cameras.txt", "1 FISHEYE 10 10 1 2 3\n", import_colmap, "no OpenCV equivalent"),
    ],
)
def test_broken_files_raise_a_clear_error(
    tmp_path: Path, name: str, text: str, reader: object, message: str
) -> None:
    path = tmp_path / name
    path.write_text(text)
    (tmp_path / "images.txt").write_text("")
    with pytest.raises(InterchangeError, match=message):
        reader(path)  # type: ignore[operator]


def test_a_camera_the_rig_lacks_is_reported(rig: RigConfig, tmp_path: Path) -> None:
    export_toml(rig, tmp_path / "Calib.toml")
    smaller = rig.model_copy(update={"cameras": rig.cameras[:2]})
    with pytest.raises(InterchangeError, match="the rig has none"):
        import_toml(tmp_path / "Calib.toml", template=smaller)

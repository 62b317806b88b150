"""The simulated 50-camera rig (rig_config/sim-50.yaml), its layout maths, and rig-config errors."""

from __future__ import annotations

import copy
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest

from drivers.config import CameraConfig, RigConfig, RigConfigError, load_rig, parse_rig
from drivers.sim.layout import (
    LayoutError,
    coverage,
    look_at,
    monotone_radius,
    sim_rig,
    visible,
    volume_outline,
)

REPO_ROOT = Path(__file__).resolve().parents[1]
SIM_50 = REPO_ROOT / "rig_config" / "sim-50.yaml"
ARM_REACH_M = 0.3
"""how far hands stick out of the volume box for a person at its edge, arms out"""


@pytest.fixture(scope="module")
def sim50() -> RigConfig:
    return load_rig(SIM_50)


def volume_grid(step: float = 0.1) -> np.ndarray:
    """The whole volume box [-1, 1] x [-1, 1] x [0, 2.3] on a grid, (N, 3) float."""
    axes = [np.linspace(-1.0, 1.0, round(2.0 / step) + 1)] * 2
    axes.append(np.linspace(0.0, 2.3, round(2.3 / step) + 1))
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def reach_shell(step: float = 0.1) -> np.ndarray:
    """Points just outside the box, where hands of a person at its edge reach (0.9-2.3 m up)."""
    lim = 1.0 + ARM_REACH_M
    xy = np.linspace(-lim, lim, round(2 * lim / step) + 1)
    z = np.linspace(0.9, 2.3, round(1.4 / step) + 1)
    pts = np.stack(np.meshgrid(xy, xy, z, indexing="ij"), axis=-1).reshape(-1, 3)
    outside = np.abs(pts[:, :2]).max(axis=1) > 1.0 + 1e-9
    return pts[outside]


# --- (a) the committed file ------------------------------------------------------------


def test_committed_sim50_has_50_unique_sim_cameras(sim50: RigConfig) -> None:
    assert sim50.name == "sim-50"
    assert len(sim50.cameras) == 50
    assert sim50.camera_ids == tuple(f"cam{i:02d}" for i in range(50))
    assert len({c.serial for c in sim50.cameras}) == 50
    assert {(c.backend, c.width, c.height) for c in sim50.cameras} == {("sim", 2048, 1088)}
    assert sim50.actor.facing == (0.0, 1.0, 0.0)
    assert (sim50.trigger.source, sim50.trigger.fps) == ("software", 30.0)
    assert (sim50.volume.min, sim50.volume.max) == ((-1.0, -1.0, 0.0), (1.0, 1.0, 2.3))


def test_committed_sim50_is_what_the_script_writes(sim50: RigConfig, tmp_path: Path) -> None:
    assert sim50 == sim_rig(), "rig_config/sim-50.yaml is stale: rerun scripts/make_sim_rig.py"
    out = tmp_path / "sim-50.yaml"
    subprocess.run(
        [sys.executable, str(REPO_ROOT / "scripts" / "make_sim_rig.py"), "-o", str(out)],
        check=True,
        capture_output=True,
        timeout=60,
    )
    assert out.read_bytes() == SIM_50.read_bytes()


def test_sim50_calibrations_are_realistic(sim50: RigConfig) -> None:
    K = np.array([c.K for c in sim50.cameras])
    dist = np.array([c.dist for c in sim50.cameras])
    centers = np.array([c.center for c in sim50.cameras])
    fx, k1 = K[:, 0, 0], dist[:, 0]
    print(f"fx: {fx.min():.0f}-{fx.max():.0f} px; k1: {k1.min():.3f}-{k1.max():.3f}")
    assert np.all((fx > 900) & (fx < 2200))
    assert np.all(np.abs(K[:, 1, 1] / fx - 1) < 2e-3)
    assert np.all(np.abs(K[:, 0, 2] - 1024) <= 12.0)
    assert np.all(np.abs(K[:, 1, 2] - 544) <= 12.0)
    assert np.all((dist[:, 0] >= -0.12) & (dist[:, 0] <= 0.05))
    assert np.all(np.abs(dist[:, 1]) <= 0.03)
    assert np.all(np.abs(dist[:, 2:4]) < 1e-3)
    assert len({round(k1, 6) for k1 in dist[:, 0]}) == 50  # every lens differs
    radius = np.hypot(centers[:, 0], centers[:, 1])
    assert np.all((radius > 2.9) & (radius < 3.6))  # inside an 8 x 8 m studio
    heights = np.round(centers[:, 2], 1)
    assert set(heights) == {0.4, 1.2, 2.0, 3.0}


def test_sim_rig_is_deterministic_and_sized() -> None:
    small = sim_rig(8, rng=3)
    assert len(small.cameras) == 8
    assert small.name == "sim-8"
    assert small == sim_rig(8, rng=3)
    assert small != sim_rig(8, rng=4)
    assert coverage(small, volume_outline(small.volume)).min() == 8


# --- (b) coverage ----------------------------------------------------------------------


@pytest.mark.parametrize("render_scale", [1.0, 0.25])
def test_every_point_a_person_reaches_is_seen_by_ten_cameras(render_scale: float) -> None:
    rig = load_rig(SIM_50, render_scale=render_scale)
    box = coverage(rig, volume_grid())
    shell = coverage(rig, reach_shell())
    print(
        f"scale {render_scale}: volume min {box.min()} median {np.median(box):.0f}; "
        f"{ARM_REACH_M} m outside min {shell.min()} median {np.median(shell):.0f}"
    )
    assert box.min() >= 10
    assert shell.min() >= 10
    # each camera frames the whole volume, 2% of the image height inside the border
    margin_px = 0.02 * rig.cameras[0].height
    assert coverage(rig, volume_outline(rig.volume), margin_px=margin_px).min() == 50


def test_coverage_counts_only_cameras_that_see_the_point(sim50: RigConfig) -> None:
    # the volume centre; far overhead and far below the floor, outside every field of view
    points = np.array([[0.0, 0.0, 1.15], [0.0, 0.0, 12.0], [0.0, 0.0, -40.0]])
    assert coverage(sim50, points).tolist() == [50, 0, 0]
    # cam00 stands at +x looking along -x: it sees across the volume, not behind itself
    cam00 = sim50.camera("cam00")
    assert visible(cam00, [[-3.0, 0.0, 0.6]]).tolist() == [True]
    assert visible(cam00, [[6.0, 0.0, 0.6]]).tolist() == [False]


def test_visible_ignores_points_folded_back_by_the_lens_model() -> None:
    R, t = look_at((0.0, -3.0, 1.0), (0.0, 0.0, 1.0))
    camera = CameraConfig.model_validate(
        {
            "id": "wide",
            "backend": "sim",
            "width": 2048,
            "height": 1088,
            "K": [[500.0, 0.0, 1024.0], [0.0, 500.0, 544.0], [0.0, 0.0, 1.0]],
            "dist": [-0.5, 0.0, 0.0, 0.0, 0.0],
            "R": R.tolist(),
            "t": t.tolist(),
        }
    )
    r_fold = monotone_radius(camera.dist)
    assert r_fold == pytest.approx(1 / np.sqrt(1.5), abs=2e-3)  # d/dr r(1 - 0.5 r^2) = 0
    point = np.array([[1.5 * 3.0, 0.0, 1.0]])  # normalized radius 1.5: far outside the lens
    pixel, _ = cv2.projectPoints(point, cv2.Rodrigues(R)[0], t, camera.K_array, camera.dist_array)
    u, v = pixel.ravel()
    assert 0 <= u <= 2048 and 0 <= v <= 1088, "the polynomial folds it into the image"
    assert visible(camera, point).tolist() == [False]


# --- (c) config errors name the camera and the field -------------------------------------


def _raw() -> dict[str, object]:
    return sim_rig(3).to_yaml_dict()


def _cam1(raw: dict[str, object]) -> dict[str, object]:
    cameras = raw["cameras"]
    assert isinstance(cameras, list)
    camera = cameras[1]
    assert isinstance(camera, dict)
    return camera


def _set(field: str, value: object) -> Callable[[dict[str, object]], None]:
    return lambda raw: _cam1(raw).__setitem__(field, value)


def _set_row(field: str, row: int, value: list[float]) -> Callable[[dict[str, object]], None]:
    def edit(raw: dict[str, object]) -> None:
        matrix = copy.deepcopy(_cam1(raw)[field])
        assert isinstance(matrix, list)
        matrix[row] = value
        _cam1(raw)[field] = matrix

    return edit


ERROR_CASES = {
    "unknown backend": (_set("backend", "gige"), "field backend", "unknown backend 'gige'"),
    "duplicate id": (_set("id", "cam00"), "camera cam00, field id", "duplicate id"),
    "non-orthonormal R": (_set("R", [[1, 0, 0], [0, 1, 0], [0, 0, 1.1]]), "field R", "orthonormal"),
    "reflection R": (_set("R", [[1, 0, 0], [0, 1, 0], [0, 0, -1]]), "field R", "det = -1"),
    "NaN in R": (_set_row("R", 0, [float("nan"), 0, 0]), "field R.0.0", "finite number"),
    "zero focal": (_set_row("K", 0, [0, 0, 1000]), "field K", "must be > 0"),
    "principal point outside": (
        _set_row("K", 0, [1100, 0, 3000]),
        "field K",
        "principal point (3000.0",
    ),
    "K not upper triangular": (_set_row("K", 1, [5, 1100, 500]), "field K", "upper triangular"),
    "K flat list": (_set("K", [1100, 0, 1024, 0, 1100, 544, 0, 0, 1]), "field K", "at most 3"),
    "K with 2 rows": (_set("K", [[1100, 0, 1024], [0, 1100, 544]]), "field K.2", "required"),
    "zero width": (_set("width", 0), "field width", "greater than 0"),
    "negative height": (_set("height", -5), "field height", "greater than 0"),
    "dist with 3 coefficients": (_set("dist", [0.1, 0, 0]), "field dist", "got 3"),
    "t with 2 entries": (_set("t", [0.0, 1.0]), "field t.2", "required"),
    "unknown camera field": (_set("focal_mm", 6), "field focal_mm", "unknown field"),
    "bad id characters": (_set("id", "cam 1"), "field id", "may only contain"),
}


@pytest.mark.parametrize("case", list(ERROR_CASES))
def test_rig_config_error_names_camera_and_field(case: str) -> None:
    edit, where, what = ERROR_CASES[case]
    raw = _raw()
    edit(raw)
    with pytest.raises(RigConfigError) as info:
        parse_rig(raw, "studio.yaml")
    message = str(info.value)
    assert message.startswith("studio.yaml: ")
    camera_id = str(_cam1(raw)["id"])
    assert f"camera {camera_id}" in message
    assert where in message
    assert what in message


def test_unknown_top_level_field_is_named() -> None:
    raw = _raw()
    raw["lens"] = "6mm"
    with pytest.raises(RigConfigError, match=r"studio.yaml: lens: unknown field"):
        parse_rig(raw, "studio.yaml")


def test_missing_file_and_invalid_yaml(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere.yaml"
    with pytest.raises(RigConfigError, match="no such rig config"):
        load_rig(missing)
    broken = tmp_path / "broken.yaml"
    broken.write_text("cameras: [\n  - id: cam00\n", encoding="utf-8")
    with pytest.raises(RigConfigError, match="broken.yaml: not valid YAML"):
        load_rig(broken)
    empty = tmp_path / "empty.yaml"
    empty.write_text("", encoding="utf-8")
    with pytest.raises(RigConfigError, match="a mapping with a 'cameras' list"):
        load_rig(empty)


# --- (d) render scale ------------------------------------------------------------------


def test_scaled_quarter_gives_512x272_with_K_scaled(sim50: RigConfig) -> None:
    quarter = load_rig(SIM_50, render_scale=0.25)
    assert quarter == sim50.scaled(0.25)
    for full, small in zip(sim50.cameras, quarter.cameras, strict=True):
        assert (small.width, small.height) == (512, 272)
        np.testing.assert_allclose(small.K_array[:2], full.K_array[:2] * 0.25, rtol=1e-12)
        np.testing.assert_array_equal(small.K_array[2], [0.0, 0.0, 1.0])
        assert (small.dist, small.R, small.t) == (full.dist, full.R, full.t)
    point = np.array([[0.3, -0.2, 1.4]])
    cam = sim50.cameras[17]
    small = quarter.cameras[17]
    rvec = cv2.Rodrigues(cam.R_array)[0]
    full_px, _ = cv2.projectPoints(point, rvec, cam.t_array, cam.K_array, cam.dist_array)
    small_px, _ = cv2.projectPoints(point, rvec, small.t_array, small.K_array, small.dist_array)
    np.testing.assert_allclose(small_px, full_px * 0.25, atol=1e-9)
    with pytest.raises(RigConfigError, match="render scale"):
        sim50.scaled(0.0)


# --- (e) look_at -----------------------------------------------------------------------


def _camera_at(
    eye: tuple[float, float, float],
    target: tuple[float, float, float],
    dist: tuple[float, ...] = (0.0,) * 5,
) -> CameraConfig:
    R, t = look_at(eye, target)
    return CameraConfig.model_validate(
        {
            "id": "probe",
            "backend": "sim",
            "width": 2048,
            "height": 1088,
            "K": [[1500.0, 0.0, 1030.0], [0.0, 1502.0, 540.0], [0.0, 0.0, 1.0]],
            "dist": list(dist),
            "R": R.tolist(),
            "t": t.tolist(),
        }
    )


def _project(camera: CameraConfig, points: np.ndarray) -> np.ndarray:
    rvec = cv2.Rodrigues(camera.R_array)[0]
    pixels, _ = cv2.projectPoints(
        np.asarray(points, dtype=np.float64),
        rvec,
        camera.t_array,
        camera.K_array,
        camera.dist_array,
    )
    return np.asarray(pixels.reshape(-1, 2))


def test_look_at_matches_an_analytic_camera() -> None:
    # at +x, 3 m from the target, looking along -x with +z up: image right = world +y
    camera = _camera_at((3.0, 0.0, 1.0), (0.0, 0.0, 1.0))
    np.testing.assert_allclose(camera.R_array, [[0, 1, 0], [0, 0, -1], [-1, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(camera.center, [3.0, 0.0, 1.0], atol=1e-12)
    pixels = _project(camera, np.array([[0.0, 0.0, 1.0], [0.0, 0.6, 1.0], [0.0, 0.0, 1.5]]))
    np.testing.assert_allclose(pixels[0], [1030.0, 540.0], atol=1e-9)
    np.testing.assert_allclose(pixels[1], [1030.0 + 1500.0 * 0.6 / 3.0, 540.0], atol=1e-9)
    np.testing.assert_allclose(pixels[2], [1030.0, 540.0 - 1502.0 * 0.5 / 3.0], atol=1e-9)


@pytest.mark.parametrize(
    "eye", [(2.1, -2.7, 0.4), (-3.3, 0.2, 2.0), (0.5, 2.9, 3.0), (-0.7, -3.1, 1.2)]
)
def test_look_at_target_lands_on_the_principal_point(eye: tuple[float, float, float]) -> None:
    target = (0.1, -0.2, 1.1)
    camera = _camera_at(eye, target, dist=(-0.1, 0.01, 1e-4, -1e-4, 0.0))
    R = camera.R_array
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(_project(camera, np.array([target])), [[1030.0, 540.0]], atol=1e-9)
    above = _project(camera, np.array([[target[0], target[1], target[2] + 0.3]]))
    assert above[0, 1] < 540.0  # world up is image up


def test_look_at_rejects_degenerate_views() -> None:
    with pytest.raises(LayoutError, match="parallel to 'up'"):
        look_at((0.0, 0.0, 3.0), (0.0, 0.0, 1.0))
    with pytest.raises(LayoutError, match="coincide"):
        look_at((1.0, 1.0, 1.0), (1.0, 1.0, 1.0))


def test_portrait_cameras_have_world_up_along_image_x(sim50: RigConfig) -> None:
    portrait = [c for c in sim50.cameras if c.center[2] < 2.5]
    assert len(portrait) == 40
    for camera in portrait:
        low, high = _project(camera, np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 2.0]]))
        assert high[0] - low[0] > 300  # long image side vertical, +x up

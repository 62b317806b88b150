"""Calibration files of other tools: COLMAP text models, OpenCV YAML/JSON, Pose2Sim TOML.

Every format is read into and written from a :class:`drivers.config.RigConfig` in our
convention (OpenCV pinhole + k1, k2, p1, p2, k3; x_cam = R x_world + t; metres).

- COLMAP (``cameras.txt``, ``images.txt``, an empty ``points3D.txt``): model ``OPENCV``
  (``FULL_OPENCV`` when k3 != 0); image names are ``<camera id>.png``. COLMAP puts the
  origin of image coordinates at the top-left *corner* of the first pixel, OpenCV at its
  centre, so cx, cy differ by 0.5 px between the two.
- OpenCV ``cv2.FileStorage`` (``.yaml``/``.yml``/``.json``): a ``cameras`` sequence of
  maps with ``camera_id``, ``image_width``, ``image_height``, ``camera_matrix``,
  ``distortion_coefficients``, ``R`` and ``T``; a file holding one camera's keys at the
  top level reads too.
- Pose2Sim (``Calib.toml``): one table per camera with ``name``, ``size``, ``matrix``,
  ``distortions``, ``rotation`` (Rodrigues vector, world -> camera), ``translation``,
  ``fisheye``; plus ``[metadata]``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import tomllib
from scipy.spatial.transform import Rotation

from drivers.config import Backend, CameraConfig, RigConfig, RigConfigError, parse_rig
from stc_service.calibration.errors import InterchangeError

Format = Literal["colmap", "opencv", "toml", "rig"]
_COLMAP_HALF_PIXEL = 0.5
_OPENCV_SUFFIXES = (".yaml", ".yml", ".json")


def guess_format(path: Path) -> Format:
    """The format a path names: a folder (or cameras.txt) is COLMAP, .toml Pose2Sim,
    .yaml/.yml/.json OpenCV unless it is one of our rig YAMLs."""
    path = Path(path)
    if path.is_dir() or path.name in ("cameras.txt", "images.txt"):
        return "colmap"
    suffix = path.suffix.lower()
    if suffix == ".toml":
        return "toml"
    if suffix in _OPENCV_SUFFIXES:
        if suffix != ".json" and path.is_file() and not _is_filestorage_yaml(path):
            return "rig"
        return "opencv"
    raise InterchangeError(
        f"{path}: cannot tell the calibration format; use a COLMAP model folder, "
        ".toml (Pose2Sim) or .yaml/.yml/.json (OpenCV)"
    )


def _is_filestorage_yaml(path: Path) -> bool:
    """OpenCV writes '%YAML:1.0' (4.x) or '%YAML 1.2' (5.x) and '!!opencv-matrix' tags."""
    head = path.read_text(encoding="utf-8", errors="replace")[:4000]
    return head.startswith("%YAML") or "!!opencv-matrix" in head


def _camera(
    camera_id: str,
    width: int,
    height: int,
    K: np.ndarray,
    dist: Sequence[float],
    R: np.ndarray,
    t: np.ndarray,
    backend: Backend,
    template: CameraConfig | None,
) -> CameraConfig:
    coefficients = [float(d) for d in dist]
    if len(coefficients) < 5:
        coefficients += [0.0] * (5 - len(coefficients))
    fields = {
        "id": camera_id,
        "backend": template.backend if template else backend,
        "serial": template.serial if template else None,
        "model": template.model if template else None,
        "width": int(width),
        "height": int(height),
        "K": [[float(v) for v in row] for row in np.asarray(K, dtype=np.float64)],
        "dist": coefficients,
        "R": [[float(v) for v in row] for row in _orthonormal(np.asarray(R, dtype=np.float64))],
        "t": [float(v) for v in np.asarray(t, dtype=np.float64).ravel()],
    }
    try:
        return CameraConfig.model_validate(fields)
    except ValueError as exc:
        raise InterchangeError(f"camera {camera_id}: not a valid calibration ({exc})") from None


def _orthonormal(R: np.ndarray) -> np.ndarray:
    """The nearest rotation (files round numbers; our configs insist on |R R^T - I| < 1e-6)."""
    U, _, Vt = np.linalg.svd(R)
    out = U @ Vt
    return out if np.linalg.det(out) > 0 else U @ np.diag([1.0, 1.0, -1.0]) @ Vt


def _rig(cameras: list[CameraConfig], template: RigConfig | None, name: str) -> RigConfig:
    if not cameras:
        raise InterchangeError(f"{name}: no cameras in the file")
    base: dict[str, object] = {"name": name}
    if template is not None:
        base = template.to_yaml_dict()
        known = {c.id for c in cameras}
        missing = [c.id for c in template.cameras if c.id not in known]
        if missing:
            raise InterchangeError(
                f"{name}: no calibration for camera(s) {', '.join(missing)} of the rig"
            )
    base["cameras"] = [c.model_dump(mode="json", exclude_none=True) for c in cameras]
    try:
        return parse_rig(base, name)
    except RigConfigError as exc:
        raise InterchangeError(str(exc)) from None


def _template_camera(template: RigConfig | None, camera_id: str) -> CameraConfig | None:
    if template is None:
        return None
    try:
        return template.camera(camera_id)
    except KeyError:
        raise InterchangeError(f"the file has camera {camera_id!r}, the rig has none") from None


def _num(value: float) -> str:
    return repr(float(value))


# --- COLMAP ------------------------------------------------------------------------------
def export_colmap(rig: RigConfig, folder: Path) -> Path:
    """Write ``cameras.txt``, ``images.txt`` and an empty ``points3D.txt`` into ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    cam_lines = [
        "# Camera list with one line of data per camera:",
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]",
        f"# Number of cameras: {len(rig.cameras)}",
    ]
    img_lines = [
        "# Image list with two lines of data per image:",
        "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
        "#   POINTS2D[] as (X, Y, POINT3D_ID)",
        f"# Number of images: {len(rig.cameras)}, mean observations per image: 0",
    ]
    for k, cam in enumerate(rig.cameras, start=1):
        d = np.zeros(8)
        d[: min(8, len(cam.dist))] = cam.dist_array[:8]
        if len(cam.dist) > 8 and np.any(cam.dist_array[8:]):
            raise InterchangeError(f"camera {cam.id}: COLMAP has no thin-prism / tilted model")
        K = cam.K_array
        head = [K[0, 0], K[1, 1], K[0, 2] + _COLMAP_HALF_PIXEL, K[1, 2] + _COLMAP_HALF_PIXEL]
        if np.any(d[4:]):
            model, params = "FULL_OPENCV", [*head, *d[:8]]
        else:
            model, params = "OPENCV", [*head, *d[:4]]
        cam_lines.append(f"{k} {model} {cam.width} {cam.height} " + " ".join(map(_num, params)))
        x, y, z, w = Rotation.from_matrix(cam.R_array).as_quat()
        if w < 0:
            x, y, z, w = -x, -y, -z, -w
        pose = " ".join(map(_num, [w, x, y, z, *cam.t_array]))
        img_lines.append(f"{k} {pose} {k} {cam.id}.png")
        img_lines.append("")
    (folder / "cameras.txt").write_text("\n".join(cam_lines) + "\n", encoding="utf-8")
    (folder / "images.txt").write_text("\n".join(img_lines) + "\n", encoding="utf-8")
    (folder / "points3D.txt").write_text(
        "# 3D point list with one line of data per point:\n"
        "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n",
        encoding="utf-8",
    )
    return folder


def _colmap_intrinsics(model: str, params: list[float]) -> tuple[np.ndarray, list[float]]:
    """COLMAP model + params -> OpenCV K (pixel centres at integers), dist."""
    if model == "SIMPLE_PINHOLE":
        f, cx, cy = params
        fx = fy = f
        dist: list[float] = []
    elif model == "PINHOLE":
        fx, fy, cx, cy = params
        dist = []
    elif model == "SIMPLE_RADIAL":
        f, cx, cy, k = params
        fx = fy = f
        dist = [k, 0.0, 0.0, 0.0]
    elif model == "RADIAL":
        f, cx, cy, k1, k2 = params
        fx = fy = f
        dist = [k1, k2, 0.0, 0.0]
    elif model == "OPENCV":
        fx, fy, cx, cy, *dist = params
    elif model == "FULL_OPENCV":
        fx, fy, cx, cy, *dist = params
        if not any(dist[5:]):
            dist = dist[:5]
    else:
        raise InterchangeError(
            f"COLMAP camera model {model} has no OpenCV equivalent here; use PINHOLE, "
            "SIMPLE_RADIAL, RADIAL, OPENCV or FULL_OPENCV"
        )
    K = np.array(
        [[fx, 0.0, cx - _COLMAP_HALF_PIXEL], [0.0, fy, cy - _COLMAP_HALF_PIXEL], [0, 0, 1.0]]
    )
    return K, [float(v) for v in dist]


def _data_lines(path: Path) -> list[str]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InterchangeError(f"{path}: no such file (a COLMAP text model needs it)") from None
    return [line for line in text.splitlines() if not line.startswith("#")]


def import_colmap(
    folder: Path, template: RigConfig | None = None, backend: Backend = "replay"
) -> RigConfig:
    """Read a COLMAP text model. Each image is one camera of the rig, its id the image
    name's stem; an image whose stem repeats (several frames of one camera) is skipped."""
    folder = Path(folder)
    if folder.is_file():
        folder = folder.parent
    cameras: dict[int, tuple[int, int, np.ndarray, list[float]]] = {}
    for line in _data_lines(folder / "cameras.txt"):
        if not line.strip():
            continue
        parts = line.split()
        try:
            K, dist = _colmap_intrinsics(parts[1], [float(p) for p in parts[4:]])
            cameras[int(parts[0])] = (int(parts[2]), int(parts[3]), K, dist)
        except InterchangeError:
            raise
        except (ValueError, IndexError):
            raise InterchangeError(f"{folder / 'cameras.txt'}: malformed line {line!r}") from None
    lines = _data_lines(folder / "images.txt")
    out: list[CameraConfig] = []
    seen: set[str] = set()
    # images.txt alternates a pose line and a (possibly empty) points line
    for pose_line in lines[0::2]:
        parts = pose_line.split()
        if not parts:
            continue
        try:
            qw, qx, qy, qz, tx, ty, tz = (float(p) for p in parts[1:8])
            width, height, K, dist = cameras[int(parts[8])]
            name = " ".join(parts[9:])
        except (ValueError, IndexError, KeyError):
            raise InterchangeError(
                f"{folder / 'images.txt'}: malformed image line {pose_line!r}"
            ) from None
        camera_id = Path(name).stem
        if camera_id in seen:
            continue
        seen.add(camera_id)
        R = Rotation.from_quat([qx, qy, qz, qw]).as_matrix()
        out.append(
            _camera(
                camera_id,
                width,
                height,
                K,
                dist,
                R,
                np.array([tx, ty, tz]),
                backend,
                _template_camera(template, camera_id),
            )
        )
    return _rig(out, template, str(folder))


# --- OpenCV FileStorage ------------------------------------------------------------------
def export_opencv(rig: RigConfig, path: Path) -> Path:
    """Write every camera into one ``cv2.FileStorage`` file (.yaml, .yml or .json)."""
    path = Path(path)
    if path.suffix.lower() not in _OPENCV_SUFFIXES:
        raise InterchangeError(f"{path}: OpenCV camera files end in .yaml, .yml or .json")
    path.parent.mkdir(parents=True, exist_ok=True)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    try:
        fs.write("nb_cameras", len(rig.cameras))
        fs.startWriteStruct("cameras", cv2.FileNode_SEQ)
        for cam in rig.cameras:
            fs.startWriteStruct("", cv2.FileNode_MAP)
            fs.write("camera_id", cam.id)
            fs.write("image_width", cam.width)
            fs.write("image_height", cam.height)
            fs.write("camera_matrix", cam.K_array)
            fs.write("distortion_coefficients", cam.dist_array.reshape(1, -1))
            fs.write("R", cam.R_array)
            fs.write("T", cam.t_array.reshape(3, 1))
            fs.endWriteStruct()
        fs.endWriteStruct()
    finally:
        fs.release()
    return path


def _opencv_camera(
    node: cv2.FileNode, fallback_id: str, template: RigConfig | None, backend: Backend
) -> CameraConfig:
    def mat(key: str) -> np.ndarray:
        value = node.getNode(key)
        if value.empty():
            raise InterchangeError(f"OpenCV camera {fallback_id}: no {key!r}")
        return np.asarray(value.mat(), dtype=np.float64)

    id_node = node.getNode("camera_id")
    camera_id = id_node.string() if not id_node.empty() else fallback_id
    R_node = node.getNode("R")
    if R_node.empty() and not node.getNode("rvec").empty():
        R = cv2.Rodrigues(mat("rvec").reshape(3))[0]
    else:
        R = mat("R").reshape(3, 3)
    T_key = "T" if not node.getNode("T").empty() else "tvec"
    return _camera(
        camera_id,
        int(node.getNode("image_width").real()),
        int(node.getNode("image_height").real()),
        mat("camera_matrix").reshape(3, 3),
        mat("distortion_coefficients").ravel().tolist(),
        R,
        mat(T_key).reshape(3),
        backend,
        _template_camera(template, camera_id),
    )


def import_opencv(
    path: Path, template: RigConfig | None = None, backend: Backend = "replay"
) -> RigConfig:
    """Read an OpenCV FileStorage camera file, or a folder of them (one camera each,
    named by file stem unless the file says ``camera_id``)."""
    path = Path(path)
    files = (
        sorted(p for p in path.iterdir() if p.suffix.lower() in _OPENCV_SUFFIXES)
        if path.is_dir()
        else [path]
    )
    out: list[CameraConfig] = []
    for file in files:
        if not file.is_file():
            raise InterchangeError(f"{file}: no such OpenCV camera file")
        try:
            fs = cv2.FileStorage(str(file), cv2.FILE_STORAGE_READ)
        except cv2.error:
            raise InterchangeError(f"{file}: not an OpenCV FileStorage file") from None
        try:
            if not fs.isOpened():
                raise InterchangeError(f"{file}: OpenCV cannot open it as a FileStorage file")
            seq = fs.getNode("cameras")
            if seq.empty():
                out.append(_opencv_camera(fs.root(), file.stem, template, backend))
            else:
                for k in range(seq.size()):
                    out.append(_opencv_camera(seq.at(k), f"cam{k:02d}", template, backend))
        finally:
            fs.release()
    return _rig(out, template, str(path))


# --- Pose2Sim TOML -----------------------------------------------------------------------
def export_toml(rig: RigConfig, path: Path) -> Path:
    """Write a Pose2Sim-style ``Calib.toml``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)

    def array(values: Iterable[float]) -> str:
        return "[ " + ", ".join(_num(v) for v in values) + "]"

    lines = []
    for cam in rig.cameras:
        d = cam.dist_array
        if len(d) > 5 and np.any(d[5:]):
            raise InterchangeError(f"camera {cam.id}: Pose2Sim TOML has no rational model")
        dist = d[:4] if len(d) < 5 or d[4] == 0 else d[:5]
        rvec = Rotation.from_matrix(cam.R_array).as_rotvec()
        lines += [
            f"[{cam.id}]",
            f'name = "{cam.id}"',
            f"size = {array([cam.width, cam.height])}",
            "matrix = [ " + ", ".join(array(row) for row in cam.K_array) + "]",
            f"distortions = {array(dist)}",
            f"rotation = {array(rvec)}",
            f"translation = {array(cam.t_array)}",
            "fisheye = false",
            "",
        ]
    lines += ["[metadata]", "adjusted = false", "error = 0.0", ""]
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def import_toml(
    path: Path, template: RigConfig | None = None, backend: Backend = "replay"
) -> RigConfig:
    """Read a Pose2Sim-style calibration TOML (fisheye cameras are refused)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InterchangeError(f"{path}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise InterchangeError(f"{path}: not valid TOML ({exc})") from None
    out: list[CameraConfig] = []
    for key, table in data.items():
        if key == "metadata" or not isinstance(table, dict):
            continue
        try:
            if table.get("fisheye", False):
                raise InterchangeError(f"{path}: camera {key} is fisheye; not supported")
            width, height = (int(round(float(v))) for v in table["size"])
            rvec = np.asarray(table["rotation"], dtype=np.float64)
            out.append(
                _camera(
                    str(table.get("name", key)),
                    width,
                    height,
                    np.asarray(table["matrix"], dtype=np.float64),
                    [float(v) for v in table["distortions"]],
                    Rotation.from_rotvec(rvec).as_matrix(),
                    np.asarray(table["translation"], dtype=np.float64),
                    backend,
                    _template_camera(template, str(table.get("name", key))),
                )
            )
        except (KeyError, TypeError, ValueError) as exc:
            if isinstance(exc, InterchangeError):
                raise
            raise InterchangeError(f"{path}: camera {key}: missing or malformed {exc}") from None
    return _rig(out, template, str(path))


# --- dispatch ----------------------------------------------------------------------------
def import_calibration(
    path: Path,
    fmt: Format | None = None,
    template: RigConfig | None = None,
    backend: Backend = "replay",
) -> RigConfig:
    """Read a calibration in any supported format (``fmt`` None: from the path)."""
    from drivers.config import load_rig

    fmt = fmt or guess_format(Path(path))
    if fmt == "colmap":
        return import_colmap(Path(path), template, backend)
    if fmt == "opencv":
        return import_opencv(Path(path), template, backend)
    if fmt == "toml":
        return import_toml(Path(path), template, backend)
    try:
        return load_rig(path)
    except RigConfigError as exc:
        raise InterchangeError(str(exc)) from None


def export_calibration(rig: RigConfig, path: Path, fmt: Format | None = None) -> Path:
    """Write a rig's calibration in a supported format. ``fmt`` None: a path without a
    suffix is a COLMAP model folder, .toml Pose2Sim, .yaml/.yml/.json OpenCV (our own rig
    YAML is ``fmt="rig"``)."""
    from drivers.config import dump_rig

    path = Path(path)
    if fmt is None:
        suffix = path.suffix.lower()
        if not suffix:
            fmt = "colmap"
        elif suffix == ".toml":
            fmt = "toml"
        elif suffix in _OPENCV_SUFFIXES:
            fmt = "opencv"
        else:
            raise InterchangeError(f"{path}: cannot tell the format from {suffix!r}")
    if fmt == "colmap":
        return export_colmap(rig, path)
    if fmt == "opencv":
        return export_opencv(rig, path)
    if fmt == "toml":
        return export_toml(rig, path)
    dump_rig(rig, path)
    return path


def max_difference(a: RigConfig, b: RigConfig) -> dict[str, float]:
    """Largest differences between two calibrations of the same cameras (by id):
    K entries (px), dist, R entries, t (m) and camera centres (m)."""
    worst = {"K": 0.0, "dist": 0.0, "R": 0.0, "t": 0.0, "center": 0.0}
    for cam in a.cameras:
        other = b.camera(cam.id)
        n = max(len(cam.dist), len(other.dist))
        da, db = np.zeros(n), np.zeros(n)
        da[: len(cam.dist)] = cam.dist_array
        db[: len(other.dist)] = other.dist_array
        worst["K"] = max(worst["K"], float(np.abs(cam.K_array - other.K_array).max()))
        worst["dist"] = max(worst["dist"], float(np.abs(da - db).max()))
        worst["R"] = max(worst["R"], float(np.abs(cam.R_array - other.R_array).max()))
        worst["t"] = max(worst["t"], float(np.abs(cam.t_array - other.t_array).max()))
        worst["center"] = max(worst["center"], float(np.linalg.norm(cam.center - other.center)))
    return {k: (v if math.isfinite(v) else math.inf) for k, v in worst.items()}

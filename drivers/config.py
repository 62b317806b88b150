"""Rig config / calibration YAML: typed models, validation and loading.

Schema (the rig YAML; ``docs/architecture.md``, "Rig YAML")::

    world: {up: +z, units: m}
    cameras:
      - {id, backend, serial, width, height, K, dist, R, t}
    trigger: {source: software, fps: 30}

Optional blocks beyond the contract: ``name``, ``volume`` (the capture volume box, world
metres) and ``actor`` (the direction the actor faces at the start, used for left/right).
Every error names the camera and the field.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

Backend = Literal["sim", "replay", "genicam", "pylon", "v4l2"]
BACKENDS: tuple[str, ...] = ("sim", "replay", "genicam", "pylon", "v4l2")
_ID_PATTERN = re.compile(r"^[A-Za-z0-9_-]+$")


class RigConfigError(ValueError):
    """A rig config that cannot be used; the message names the camera and the field."""


class _Strict(BaseModel):
    # allow_inf_nan=False: a NaN or inf calibration entry slips past every range check
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class WorldConfig(_Strict):
    up: Literal["+z"] = "+z"
    units: Literal["m"] = "m"


class VolumeConfig(_Strict):
    """Axis-aligned capture volume in world metres."""

    min: tuple[float, float, float] = (-1.0, -1.0, 0.0)
    max: tuple[float, float, float] = (1.0, 1.0, 2.3)

    @model_validator(mode="after")
    def _ordered(self) -> VolumeConfig:
        if any(lo >= hi for lo, hi in zip(self.min, self.max, strict=True)):
            raise ValueError("volume.min must be below volume.max on every axis")
        return self


class ActorConfig(_Strict):
    """Where the actor faces at the start of a take (unit vector in the floor plane)."""

    facing: tuple[float, float, float] = (0.0, 1.0, 0.0)


class TriggerConfig(_Strict):
    source: Literal["software", "hardware", "action", "usb"] = "software"
    fps: float = Field(30.0, gt=0, le=1000)
    device: str | None = None
    """USB trigger box (``vid:pid``) or action-command group, where the source needs one."""


class CameraConfig(_Strict):
    """One camera: how to find it and its full calibration (OpenCV model)."""

    id: str
    backend: Backend
    serial: str | None = None
    model: str | None = None
    width: int = Field(gt=0, le=20000)
    height: int = Field(gt=0, le=20000)
    K: tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
    dist: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    R: tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
    t: tuple[float, float, float]

    @field_validator("id")
    @classmethod
    def _id_chars(cls, value: str) -> str:
        if not _ID_PATTERN.match(value):
            raise ValueError(f"id {value!r} may only contain letters, digits, '_' and '-'")
        return value

    @field_validator("dist")
    @classmethod
    def _dist_len(cls, value: tuple[float, ...]) -> tuple[float, ...]:
        if len(value) not in (4, 5, 8, 12, 14):
            raise ValueError(f"dist must have 4, 5, 8, 12 or 14 coefficients, got {len(value)}")
        return value

    @model_validator(mode="after")
    def _calibration(self) -> CameraConfig:
        K = np.asarray(self.K)
        if not (K[0, 0] > 0 and K[1, 1] > 0):
            raise ValueError("K: focal lengths fx = K[0][0] and fy = K[1][1] must be > 0")
        if not np.allclose(K[2], [0, 0, 1]) or K[1, 0] != 0:
            raise ValueError("K: must be upper triangular with last row [0, 0, 1]")
        if not (0 <= K[0, 2] <= self.width and 0 <= K[1, 2] <= self.height):
            raise ValueError(
                f"K: principal point ({K[0, 2]}, {K[1, 2]}) lies outside the "
                f"{self.width}x{self.height} image"
            )
        R = np.asarray(self.R)
        err = float(np.abs(R @ R.T - np.eye(3)).max())
        if err > 1e-6 or np.linalg.det(R) < 0:
            raise ValueError(
                f"R: must be a rotation matrix (orthonormal, det +1); |R R^T - I| = {err:.2e}, "
                f"det = {np.linalg.det(R):.4f}"
            )
        return self

    # --- derived arrays ----------------------------------------------------------
    @property
    def K_array(self) -> np.ndarray:
        """K : (3, 3) float"""
        return np.asarray(self.K, dtype=np.float64)

    @property
    def R_array(self) -> np.ndarray:
        """R : (3, 3) float, world -> camera"""
        return np.asarray(self.R, dtype=np.float64)

    @property
    def t_array(self) -> np.ndarray:
        """t : (3,) float, world -> camera, metres"""
        return np.asarray(self.t, dtype=np.float64)

    @property
    def dist_array(self) -> np.ndarray:
        return np.asarray(self.dist, dtype=np.float64)

    @property
    def center(self) -> np.ndarray:
        """Camera centre in world metres, (3,) float."""
        return -self.R_array.T @ self.t_array

    def scaled(self, scale: float) -> CameraConfig:
        """The same camera at ``scale`` times the resolution (K scaled, distortion unchanged)."""
        if scale == 1.0:
            return self
        width = max(1, round(self.width * scale))
        height = max(1, round(self.height * scale))
        sx, sy = width / self.width, height / self.height
        K = self.K_array.copy()
        K[0] *= sx
        K[1] *= sy
        K[2] = (0.0, 0.0, 1.0)
        return self.model_copy(
            update={"width": width, "height": height, "K": tuple(map(tuple, K.tolist()))}
        )


class RigConfig(_Strict):
    name: str = "rig"
    world: WorldConfig = WorldConfig()
    volume: VolumeConfig = VolumeConfig()
    actor: ActorConfig = ActorConfig()
    cameras: tuple[CameraConfig, ...] = Field(min_length=1)
    trigger: TriggerConfig = TriggerConfig()

    @model_validator(mode="after")
    def _unique_ids(self) -> RigConfig:
        seen: set[str] = set()
        for cam in self.cameras:
            if cam.id in seen:
                raise ValueError(f"camera {cam.id}, field id: duplicate id")
            seen.add(cam.id)
        return self

    def camera(self, camera_id: str) -> CameraConfig:
        for cam in self.cameras:
            if cam.id == camera_id:
                return cam
        raise KeyError(f"no camera {camera_id!r} in rig {self.name!r}")

    @property
    def camera_ids(self) -> tuple[str, ...]:
        return tuple(c.id for c in self.cameras)

    def scaled(self, scale: float) -> RigConfig:
        """The rig at ``scale`` times the nominal resolution (e.g. 0.25: 2048x1088 -> 512x272)."""
        if not 0 < scale <= 4:
            raise RigConfigError(f"render scale must be in (0, 4], got {scale}")
        return self.model_copy(update={"cameras": tuple(c.scaled(scale) for c in self.cameras)})

    def to_yaml_dict(self) -> dict[str, object]:
        return self.model_dump(mode="json", exclude_none=True)


def _format_errors(raw: object, exc: ValidationError) -> str:
    lines = []
    cameras = raw.get("cameras") if isinstance(raw, dict) else None
    errors = exc.errors()
    if any(e["loc"][:1] == ("cameras",) and len(e["loc"]) > 1 for e in errors):
        # pydantic also reports the partially validated list as too short; that is noise
        errors = [e for e in errors if not (e["loc"] == ("cameras",) and e["type"] == "too_short")]
    for err in errors:
        loc = list(err["loc"])
        where = ".".join(str(p) for p in loc)
        if len(loc) >= 2 and loc[0] == "cameras" and isinstance(loc[1], int):
            cam_id = "?"
            if isinstance(cameras, list) and loc[1] < len(cameras):
                entry = cameras[loc[1]]
                if isinstance(entry, dict):
                    cam_id = str(entry.get("id", "?"))
            field = ".".join(str(p) for p in loc[2:])
            msg = err["msg"].removeprefix("Value error, ")
            if not field:  # a whole-camera check: its message starts with the field name
                field, _, msg = msg.partition(": ") if ": " in msg else ("(camera)", "", msg)
            if err["type"] == "literal_error" and loc[2:] == ["backend"]:
                msg = f"unknown backend {err.get('input')!r}; expected one of {', '.join(BACKENDS)}"
            if err["type"] == "extra_forbidden":
                msg = "unknown field"
            lines.append(f"camera {cam_id} (cameras[{loc[1]}]), field {field}: {msg}")
        else:
            msg = err["msg"].removeprefix("Value error, ")
            if err["type"] == "extra_forbidden":
                msg = "unknown field"
            lines.append(f"{where}: {msg}" if where else msg)
    return "; ".join(lines)


def parse_rig(raw: object, source: str = "<rig>") -> RigConfig:
    """Validate a parsed YAML document as a rig config."""
    if not isinstance(raw, dict):
        raise RigConfigError(f"{source}: a rig config is a mapping with a 'cameras' list")
    try:
        return RigConfig.model_validate(raw)
    except ValidationError as exc:
        raise RigConfigError(f"{source}: {_format_errors(raw, exc)}") from None


def load_rig(path: str | Path, render_scale: float = 1.0) -> RigConfig:
    """Read and validate a rig YAML; ``render_scale`` rescales every camera."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise RigConfigError(f"{path}: no such rig config") from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise RigConfigError(f"{path}: not valid YAML: {exc}") from None
    rig = parse_rig(raw, str(path))
    return rig.scaled(render_scale) if render_scale != 1.0 else rig


class _RigDumper(yaml.SafeDumper):
    """Lists of numbers in flow style (``K: [[fx, 0, cx], ...]``), everything else block."""


def _represent_list(dumper: yaml.SafeDumper, data: list[object]) -> yaml.Node:
    leaf = all(not isinstance(v, dict) for v in data) and all(
        not isinstance(v, list) or all(not isinstance(w, (list, dict)) for w in v) for v in data
    )
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=leaf)


_RigDumper.add_representer(list, _represent_list)


def rig_yaml(rig: RigConfig) -> str:
    return yaml.dump(rig.to_yaml_dict(), Dumper=_RigDumper, sort_keys=False, width=120)


def dump_rig(rig: RigConfig, path: str | Path) -> None:
    """Write a rig YAML atomically."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(rig_yaml(rig), encoding="utf-8")
    tmp.replace(path)

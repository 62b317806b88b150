"""What the package declares matches what it uses and what was tested: Python >= 3.11, every
declared dependency pinned in constraints.txt within its declared bounds, no declared runtime
dependency left unused (python-multipart removed; httpx2 stays, starlette's test client needs
it), the camera SDKs only in the ``cameras`` extra, and every installer
(scripts/setup.sh, docker/Dockerfile) installing from the constraints file."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import tomllib
from packaging.requirements import Requirement
from packaging.specifiers import SpecifierSet
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parent.parent
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
IMPORT_NAMES = {
    "opencv-contrib-python-headless": "cv2",
    "pyusb": "usb",
    "pyyaml": "yaml",
    "pydantic-settings": "pydantic_settings",
    "pillow": "PIL",
    "scikit-image": "skimage",
}
"""Distribution -> import name where they differ."""
USED_THROUGH = {
    "jinja2": "fastapi.templating",
    "uvicorn": "uvicorn",
    "cryptography": "distributed.security",  # Security.temporary() makes the TLS credentials
}
"""Dependencies that another package's module loads (the code imports that module)."""


def _constraints() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            name, _, version = line.partition("==")
            assert version, f"constraints.txt: {line!r} is not pinned with =="
            pins[canonicalize_name(name)] = version
    return pins


def _declared() -> list[Requirement]:
    extras = PROJECT["optional-dependencies"]
    return [Requirement(r) for r in PROJECT["dependencies"] + extras["cameras"] + extras["dev"]]


def test_python_bound_is_the_one_the_code_needs() -> None:
    assert SpecifierSet(PROJECT["requires-python"]) == SpecifierSet(">=3.11")
    assert sys.version_info >= (3, 11)  # tomllib (imported above) is 3.11+


def test_every_declared_dependency_is_pinned_within_its_bounds() -> None:
    pins = _constraints()
    for requirement in _declared():
        name = canonicalize_name(requirement.name)
        assert name in pins, f"{requirement.name} is not pinned in constraints.txt"
        assert requirement.specifier.contains(pins[name], prereleases=True), (
            f"constraints.txt pins {name}=={pins[name]}, outside {requirement.specifier}"
        )


def test_bounds_cover_the_apis_the_code_calls() -> None:
    bounds = {canonicalize_name(r.name): r.specifier for r in _declared()}
    # fastapi.sse arrived in FastAPI 0.135; pycolmap's extract_features lost its own
    # camera_model argument (which overrode ImageReaderOptions.camera_model) in 4.0
    assert not bounds["fastapi"].contains("0.134.0") and bounds["fastapi"].contains("0.135.0")
    assert not bounds["pycolmap"].contains("3.13.0") and bounds["pycolmap"].contains("4.0.0")


def test_runtime_dependencies_are_used_and_camera_sdks_are_an_extra() -> None:
    sources = "\n".join(
        p.read_text()
        for folder in ("stc_service", "drivers")
        for p in (ROOT / folder).rglob("*.py")
    )
    for text in PROJECT["dependencies"]:
        name = canonicalize_name(Requirement(text).name)
        module = USED_THROUGH.get(name) or IMPORT_NAMES.get(name, name.replace("-", "_"))
        assert re.search(rf"^\s*(import|from) {module}\b", sources, re.M), f"{name} is unused"
    runtime = {canonicalize_name(Requirement(r).name) for r in PROJECT["dependencies"]}
    cameras = {
        canonicalize_name(Requirement(r).name) for r in PROJECT["optional-dependencies"]["cameras"]
    }
    assert cameras == {"pypylon", "harvesters", "genicam"} and not runtime & cameras
    everything = {canonicalize_name(r.name) for r in _declared()}
    assert "python-multipart" not in everything  # no form or file parameters in the API


def test_installers_install_from_the_constraints_file() -> None:
    setup = (ROOT / "scripts" / "setup.sh").read_text()
    assert setup.count("-c constraints.txt") == 2 and '".[cameras,dev]"' in setup
    dockerfile = (ROOT / "docker" / "Dockerfile").read_text()
    assert "COPY pyproject.toml README.md constraints.txt" in dockerfile
    assert re.search(r"pip install -c constraints.txt \"\.\[\$\{STC_EXTRAS\}\]\"", dockerfile)

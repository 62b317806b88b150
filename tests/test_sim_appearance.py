"""The randomised studio: presets and seeds are reproducible, and each one changes what it
says (backdrop colour, camera gain and noise, body shadows, motion blur)."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from drivers.sim.actions import make_action
from drivers.sim.appearance import (
    CLOTHING_PRESETS,
    STUDIO_PRESETS,
    AppearanceError,
    clothing_texture,
    colour_temperature,
    studio_look,
)
from drivers.sim.body import BODY_SHAPES, BodyModel, load_body_asset
from drivers.sim.render import Renderer, SurfaceMesh
from drivers.sim.scene import SimOptions
from drivers.sim.texture import Material
from tests.rigs import small_sim_rig

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def mesh() -> SurfaceMesh:
    body = BodyModel(load_body_asset(), BODY_SHAPES["default"])
    posed = body.pose(make_action("arm-stretch", body).pose_at(1.0))
    return SurfaceMesh(posed.vertices, posed.faces, posed.texcoords, posed.material)


def _renderer(studio: str, clothing: str, n: int = 4, seed: int = 0) -> Renderer:
    rig = small_sim_rig(n_cameras=n, scale=0.0625)
    look = studio_look(studio, len(rig.cameras), seed=seed)
    return Renderer(
        rig.cameras,
        look.studio,
        seed=seed,
        texture=clothing_texture(clothing, look),
        responses=look.responses,
    )


def test_every_preset_and_a_seed_resolve_and_a_seed_is_reproducible() -> None:
    for studio in (*STUDIO_PRESETS, "7"):
        look = studio_look(studio, 3)
        for clothing in (*CLOTHING_PRESETS, "7"):
            assert len(clothing_texture(clothing, look).looks) == len(Material)
    a, b = studio_look("11", 5), studio_look("11", 5)
    assert a == b and a.responses is not None and len(a.responses) == 5
    assert studio_look("12", 5) != a


def test_unknown_presets_are_refused_with_the_choices() -> None:
    with pytest.raises(AppearanceError, match="grey"):
        studio_look("sunset", 2)
    with pytest.raises(AppearanceError, match=">= 0"):
        studio_look("-3", 2)
    with pytest.raises(ValidationError, match="mottled"):
        SimOptions(appearance="paisley")


def test_backdrop_clothing_copies_the_backdrop_colour() -> None:
    look = studio_look("green-screen", 1)
    shirt = clothing_texture("backdrop", look).looks[Material.SHIRT]
    assert np.allclose(shirt.primary, look.backdrop_albedo(), atol=1e-6)
    assert shirt.primary[1] > 2 * shirt.primary[0]  # green, like the screen


def test_colour_temperature_is_warm_below_and_cool_above_daylight() -> None:
    warm, day, cool = (np.array(colour_temperature(k)) for k in (3000, 6500, 9000))
    assert warm[0] > warm[2] and np.allclose(day, 1.0, atol=0.01) and cool[2] > cool[0]


def test_cameras_of_a_varied_studio_differ_in_gain_and_noise(mesh: SurfaceMesh) -> None:
    renderer = _renderer("grey", "default", n=4)
    assert renderer.responses is not None
    plates = [renderer.clean_plate(c.id).astype(float) for c in renderer.cameras]
    # noise: a second plate of the same camera differs by the camera's own noise level
    for cam, response in zip(renderer.cameras, renderer.responses, strict=True):
        diff = renderer.clean_plate(cam.id, 1).astype(float) - renderer.clean_plate(cam.id, 0)
        assert diff.std() == pytest.approx(np.sqrt(2) * response.noise_sigma, rel=0.25)
    neutral = Renderer(renderer.cameras, renderer.studio, noise_sigma=0.0)
    for cam, plate, response in zip(renderer.cameras, plates, renderer.responses, strict=True):
        ratio = plate.mean(axis=(0, 1)) / neutral.clean_plate(cam.id).astype(float).mean(
            axis=(0, 1)
        )
        assert ratio == pytest.approx(response.factors(), rel=0.03)


def test_body_shadows_darken_the_person_and_motion_blur_smears_it(mesh: SurfaceMesh) -> None:
    look = studio_look("hard-light", 4)
    rig = small_sim_rig(n_cameras=4, scale=0.0625)
    lit = Renderer(rig.cameras, replace(look.studio, body_shadows=False), noise_sigma=0)
    shadowed = Renderer(rig.cameras, look.studio, noise_sigma=0)
    a, masks = lit.render_with_masks(mesh, 0)
    b, _ = shadowed.render_with_masks(mesh, 0)
    for c in a:
        before = a[c][masks[c]].astype(float).sum(axis=1)
        after = b[c][masks[c]].astype(float).sum(axis=1)
        assert np.all(after <= before + 3)  # a shadow only ever takes light away
    in_shadow = [
        float(np.mean(b[c][masks[c]].astype(float).sum(axis=1) < 0.75 * a[c][masks[c]].sum(axis=1)))
        for c in a
    ]
    assert max(in_shadow) > 0.02
    moved = SurfaceMesh(mesh.vertices + [0.03, 0.0, 0.0], mesh.faces, mesh.texcoords, mesh.material)
    blurred, union = lit.render_with_masks(mesh, 0, shutter_open=moved)
    for c in a:
        assert union[c].sum() > masks[c].sum()  # the true silhouette covers both poses
        assert not np.array_equal(blurred[c], a[c])


def test_capture_refuses_an_unknown_studio_in_one_line() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "stc_service.cli", "capture", "--studio", "sunset", "-o", "x"],
        capture_output=True,
        text=True,
        cwd=REPO,
        check=False,
    )
    assert result.returncode != 0
    assert "unknown studio 'sunset'" in result.stderr and "Traceback" not in result.stderr

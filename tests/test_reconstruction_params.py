"""The reconstruction settings: declared ranges reject bad values by name, and survive a worker."""

from __future__ import annotations

import pickle
from dataclasses import replace
from typing import Any

import pytest

from stc_service.reconstruction.coarse_to_fine import CoarseToFineParams
from stc_service.reconstruction.hull import HullParams
from stc_service.reconstruction.informative import InformativeParams
from stc_service.reconstruction.mesh import MeshParams
from stc_service.reconstruction.preview import PreviewParams
from stc_service.reconstruction.refine import RefineParams
from stc_service.reconstruction.shadow import FloorShadowParams
from stc_service.reconstruction.silhouette import SilhouetteParams

# a value just outside each declared bound, one table for the lower bounds, one for the upper
BELOW_RANGE: dict[type[Any], dict[str, float]] = {
    HullParams: {"voxel_size": 0.0, "levels": 0, "max_missed_views": -1, "margin": 0.99},
    MeshParams: {"downsample_voxel": 0.0, "support_distance": -0.01, "poisson_depth": 3},
    PreviewParams: {"width": 15, "voxel_size": -0.02, "levels": 0, "max_missed_views": -1},
    RefineParams: {
        "colour_threshold": 0.0,
        "min_views": 1,
        "max_rounds": -1,
        "max_depth": -1e-3,
        "max_view_angle_deg": 0.0,
        "smoothing_window": 0,
        "blur_sigma_px": -0.1,
    },
    SilhouetteParams: {
        "blur_sigma_px": -0.1,
        "close_radius_px": -1,
        "max_hole_area_px": -1,
        "low_threshold": 0.0,
        "shadow_min_ratio": 0.0,
    },
    CoarseToFineParams: {
        "coarse_factor": 1,
        "window_margin_px": -1,
        "noise_step": 0,
        "screen_row_step": 0,
    },
    FloorShadowParams: {"cell": 0.0, "margin": -1.0, "min_ratio": 0.0},
    InformativeParams: {
        "voxel_size": 0.0,
        "colour_tolerance": 0.0,
        "missed_fraction": -0.01,
        "min_support_fraction": 0.0,
        "min_views": 1,
        "levels": 0,
    },
}
ABOVE_RANGE: dict[type[Any], dict[str, float]] = {
    MeshParams: {"poisson_depth": 13},
    RefineParams: {"max_view_angle_deg": 90.0},
    SilhouetteParams: {"shadow_min_ratio": 1.01, "min_area_fraction": 1.0, "noise_exponent": 1.5},
    FloorShadowParams: {"max_ratio": 1.01},
    InformativeParams: {"missed_fraction": 1.0, "min_support_fraction": 1.0},
}
OUT_OF_RANGE = [
    (params, name, value)
    for table in (BELOW_RANGE, ABOVE_RANGE)
    for params, values in table.items()
    for name, value in values.items()
]


@pytest.mark.parametrize(("params", "name", "value"), OUT_OF_RANGE)
def test_a_value_out_of_range_is_refused_by_name(
    params: type[Any], name: str, value: float
) -> None:
    with pytest.raises(ValueError, match=rf"{params.__name__}\n{name}\n"):
        params(**{name: value})


@pytest.mark.parametrize(
    ("params", "fields", "named"),
    [
        (HullParams, {"max_missed_views": 3, "min_views": 3}, "min_views must exceed"),
        (PreviewParams, {"max_missed_views": 4, "min_views": 2}, "min_views must exceed"),
        (SilhouetteParams, {"low_threshold": 9.0, "high_threshold": 8.0}, "high_threshold"),
        (FloorShadowParams, {"min_ratio": 0.5, "max_ratio": 0.5}, "min_ratio must be below"),
    ],
)
def test_fields_that_bound_each_other_are_checked_together(
    params: type[Any], fields: dict[str, float], named: str
) -> None:
    with pytest.raises(ValueError, match=f"{params.__name__}: {named}"):
        params(**fields)


def test_replace_checks_the_new_values() -> None:
    hull = HullParams()
    assert replace(hull, min_views=8).min_views == 8
    with pytest.raises(ValueError, match="voxel_size"):
        replace(hull, voxel_size=-1.0)


@pytest.mark.parametrize(
    "params",
    [
        HullParams(voxel_size=0.01, levels=3),
        MeshParams(poisson_depth=6),
        PreviewParams(width=128),
        RefineParams(max_rounds=2),
        SilhouetteParams().scaled(2.0),
        CoarseToFineParams(coarse_factor=8),
        FloorShadowParams(own_ratio_slack=None),
        InformativeParams(levels=2),
    ],
)
def test_settings_pickle_to_a_worker_unchanged_and_stay_frozen(params: Any) -> None:
    copy = pickle.loads(pickle.dumps(params))
    assert copy == params and hash(copy) == hash(params)
    with pytest.raises(AttributeError):
        params.min_views = 99

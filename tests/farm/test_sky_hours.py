"""The pure half of farm/validation/sky_hours.py: one hour's World parameters are the
continuous Perez sky of climate/perez.py in the room frame, and the picked hours fall in
their classes."""

import math

import numpy as np
import pytest

from lightloop.climate.perez import relative_luminance, sky_luminance
from lightloop.climate.sky import annual_sky
from lightloop.climate.weather import read_weather
from lightloop.farm.validation.sky_hours import HOUR_CLASSES, hour_sky, pick_hours


@pytest.fixture(scope="module")
def asky():
    return annual_sky(read_weather())


@pytest.mark.parametrize("north", [0.0, 30.0, -115.0])
def test_hour_sky_is_the_continuous_perez_sky_in_the_room_frame(asky, north):
    """``scale x lv`` at room-frame directions, turned back to the compass frame, is
    ``sky_luminance / 683``; the sun vector's compass bearing (the room bearing plus
    ``north``, as set_world_patch reads a ray) is the sun's azimuth, its altitude the
    model's."""
    for t in pick_hours(asky):
        s = hour_sky(asky, t, north)
        x, y, z = s["sun_room"]
        bearing = (math.degrees(math.atan2(x, y)) + north) % 360.0
        assert bearing == pytest.approx(asky.sun_azimuth_deg[t] % 360.0, abs=1e-9)
        assert z == pytest.approx(math.cos(math.radians(asky.condition.zenith_deg[t])), abs=1e-12)
        rng = np.random.default_rng(t)
        v = rng.normal(size=(50, 3))
        v[:, 2] = np.abs(v[:, 2]) + 0.05
        room = v / np.linalg.norm(v, axis=1, keepdims=True)
        n = math.radians(north)                       # room frame -> compass frame
        compass = np.stack([room[:, 0] * math.cos(n) + room[:, 1] * math.sin(n),
                            -room[:, 0] * math.sin(n) + room[:, 1] * math.cos(n), room[:, 2]], axis=1)
        ours = s["scale"] * relative_luminance(np.array([s["coefficients"]]),
                                               np.array([s["sun_room"]]), room)[0]
        ref = sky_luminance(_one(asky.condition, t), asky.sun_azimuth_deg[t:t + 1],
                            asky.diffuse_lux[t:t + 1] / asky.condition.diffuse_efficacy_lm_per_w[t:t + 1],
                            compass)[0] / 683.0
        np.testing.assert_allclose(ours, ref, rtol=1e-9)
        assert s["ground"] == pytest.approx(asky.sky[t, 0] / 683.0)


def _one(cond, t):
    """Hour t of a SkyCondition (its arrays sliced)."""
    from dataclasses import fields, replace
    return replace(cond, **{f.name: getattr(cond, f.name)[t:t + 1] for f in fields(cond)
                            if isinstance(getattr(cond, f.name), np.ndarray)})


def test_picked_hours_fall_in_their_classes(asky):
    hours = pick_hours(asky)
    assert len(hours) == len(HOUR_CLASSES)        # the default year has every class
    for t, ((e0, e1), (a0, a1)) in zip(hours, HOUR_CLASSES):
        assert e0 <= asky.condition.epsilon[t] < e1 and a0 < asky.sun_elevation_deg[t] < a1

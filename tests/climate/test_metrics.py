"""Annual metrics on hand-made illuminance series with known answers."""

import numpy as np
import pytest

from lightloop.climate import metrics as M


def test_da_sda_on_a_known_series():
    T = 100
    E = np.zeros((T, 4))
    E[:60, 0] = 300.0                 # exactly at the threshold for 60 % of the hours
    E[:49, 1] = 1000.0                # 49 %: just short of sDA's 50 %
    E[:, 2] = 299.999                 # never
    E[:, 3] = 5000.0                  # always
    da = M.daylight_autonomy(E)
    assert da == pytest.approx([0.6, 0.49, 0.0, 1.0])
    assert M.spatial_daylight_autonomy(E) == pytest.approx(0.5)     # points 0 and 3
    hours = np.zeros(T, bool)
    hours[:50] = True                 # only the first 50 hours count
    assert M.daylight_autonomy(E, hours=hours) == pytest.approx([1.0, 0.98, 0.0, 1.0])
    with pytest.raises(ValueError, match="no analysis hours"):
        M.daylight_autonomy(E, hours=np.zeros(T, bool))


def test_ase_counts_more_than_250_hours_of_direct_sun():
    T = 3650
    S = np.zeros((T, 3))
    S[:250, 0] = 1000.0               # exactly 250 h: not "more than 250"
    S[:251, 1] = 1000.0               # 251 h
    S[:, 2] = 999.0
    assert list(M.sun_hours(S)) == [250, 251, 0]
    assert M.annual_sunlight_exposure(S) == pytest.approx(1 / 3)


def test_udi_bands_partition_the_hours():
    E = np.array([[50.0], [100.0], [299.0], [300.0], [3000.0], [3001.0]])
    u = M.useful_daylight_illuminance(E)
    assert [float(u[k][0]) * 6 for k in ("fell_short", "supplementary", "autonomous", "exceeded")] \
        == pytest.approx([1, 2, 2, 1])
    rng = np.random.default_rng(0)
    X = rng.lognormal(6, 1.5, (1000, 20))
    total = sum(M.useful_daylight_illuminance(X).values())
    assert total == pytest.approx(np.ones(20))


def test_target_met_with_tolerance_and_per_point_targets():
    E = np.array([[490.0, 200.0], [500.0, 250.0], [600.0, 100.0]])
    assert M.target_met(E, 500.0) == pytest.approx([2 / 3, 0.0])
    assert M.target_met(E, 500.0, tolerance=0.02) == pytest.approx([1.0, 0.0])
    assert M.target_met(E, [500.0, 200.0]) == pytest.approx([2 / 3, 2 / 3])


def test_lm83_hours_are_3650_a_year():
    hour = np.tile(np.arange(24), 365)
    h = M.lm83_hours(hour)
    assert h.sum() == 3650 and h[8] and not h[18] and not h[7]
    res = M.annual_metrics(np.full((8760, 5), 400.0), np.zeros((8760, 5)), h)
    assert res.sda == 1.0 and res.ase == 0.0 and res.analysis_hours == 3650
    assert res.to_json()["UDI_mean"]["autonomous"] == pytest.approx(1.0)

"""The reference strategies (controller/strategies.py): fixed output and the harvesting dimmer."""

import numpy as np
import pytest

from lightloop.controller.strategies import fixed_output, harvesting_dimmer
from lightloop.controller.toyroom import make_toy_bundle

LUM = np.array([0.2126, 0.7152, 0.0722])


@pytest.fixture(scope="module")
def toy():
    return make_toy_bundle(3, 2, n_times=24, floor_res=20)


def _usp(b):
    return np.tile([0.48, 0.50, 0.52], b.n_fixtures)


def test_fixed_output_is_constant(toy):
    u = _usp(toy)
    tr = fixed_output(toy.C, toy.D, u, power_w=toy.power_w)
    assert np.all(tr.u == u) and tr.y == pytest.approx(u @ toy.C.T + toy.D)
    assert tr.power_w == pytest.approx(np.full(toy.n_times, u @ toy.power_w.ravel()))


def test_dimmer_without_daylight_holds_the_design(toy):
    u = _usp(toy)
    y_des = toy.C @ u
    tr = harvesting_dimmer(toy.C, np.zeros_like(toy.D), y_des, u, range(toy.n_fixtures))
    assert tr.level == pytest.approx(np.ones_like(tr.level))
    assert tr.y == pytest.approx(np.broadcast_to(y_des, tr.y.shape))


def test_dimmer_converges_to_each_sensor_at_its_setpoint(toy):
    """Where no fixture is clipped, the decentralised integral loop settles at the solution
    of the linear system 'every sensor's photopic reading = its setpoint' (an independent
    solve), so its readings equal the setpoint's brightness."""
    u = _usp(toy)
    y_des = toy.C @ u
    N = toy.n_fixtures
    d = 0.3 * np.tile(toy.C @ u, (3, 1)) * np.array([[0.2], [0.5], [0.8]])     # some daylight
    tr = harvesting_dimmer(toy.C, d, y_des, u, range(N), iterations=400)
    Lw = np.kron(np.eye(N), LUM[None, :])
    G = np.einsum("nik,ik->ni", (Lw @ toy.C).reshape(N, N, 3), u.reshape(N, 3))
    for t in range(3):
        lam = np.linalg.solve(G, Lw @ y_des - Lw @ d[t])
        assert np.all((lam > 0) & (lam < 1))
        assert tr.level[t] == pytest.approx(lam, rel=1e-6)
        assert Lw @ tr.y[t] == pytest.approx(Lw @ y_des, rel=1e-6)
    assert np.all(tr.residual < 1e-6)


def test_dimmer_limits_and_errors(toy):
    u = _usp(toy)
    y_des = toy.C @ u
    bright = np.tile(10 * y_des, (2, 1))                     # daylight far above the setpoint
    tr = harvesting_dimmer(toy.C, bright, y_des, u, range(toy.n_fixtures), min_level=0.1)
    assert tr.level == pytest.approx(np.full_like(tr.level, 0.1))
    dark = harvesting_dimmer(2 * toy.C, np.zeros((1, toy.C.shape[0])), 4 * y_des, u,
                             range(toy.n_fixtures))        # needs twice the design: full command
    assert dark.level.max() == pytest.approx(1 / 0.52)
    with pytest.raises(ValueError, match="gain"):
        harvesting_dimmer(toy.C, toy.D, y_des, u, range(toy.n_fixtures), gain=2.5)
    with pytest.raises(ValueError, match="sensor_of"):
        harvesting_dimmer(toy.C, toy.D, y_des, u, [99] * toy.n_fixtures)

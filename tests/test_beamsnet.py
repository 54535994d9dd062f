import dataclasses

import numpy as np
import pytest
import torch

from dvlprob.config import BeamsNetConfig, SimConfig, TrainerConfig
from dvlprob.data.context import build_context
from dvlprob.data.sim import simulate_trajectory
from dvlprob.dvl import janus_matrix, least_squares, simulate_beams
from dvlprob.estimators import BeamsNet
from dvlprob.estimators.beamsnet import BeamsNetV1, BeamsNetV2

#: One xdist worker runs this module, so that the trained network (a module fixture) is made once.
pytestmark = pytest.mark.xdist_group("beamsnet")


def test_architectures_have_the_published_layer_sizes():
    v2 = BeamsNetV2()
    assert v2.fc[1].in_features == 18 and v2.fc[1].out_features == 16 and v2.fc[3].out_features == 2
    assert (v2.head.in_features, v2.head.out_features) == (6, 3)
    v1 = BeamsNetV1()
    widths = [m.in_features for m in v1.fc if isinstance(m, torch.nn.Linear)]
    assert widths == [1188, 512, 256, 64] and v1.head.in_features == 6
    assert sum(isinstance(m, torch.nn.Dropout) and m.p == 0.2 for m in v1.fc) == 2
    out = v1(torch.zeros(5, 4, 4), torch.zeros(5, 100, 6))
    assert out.shape == (5, 3)


def test_context_windows_are_the_past_pings_and_imu_samples():
    traj = simulate_trajectory(1, SimConfig(duration_s=20.0, gt_samples=20))
    beams = np.arange(20 * 4, dtype=float).reshape(20, 4)
    ctx = build_context(traj, beams)
    np.testing.assert_array_equal(ctx.beam_window[10], beams[7:11])
    np.testing.assert_array_equal(ctx.beam_window[1], beams[[0, 0, 0, 1]])  # padded with ping 0
    k = np.searchsorted(traj.imu.t, traj.dvl.t[10], side="right")
    np.testing.assert_array_equal(ctx.imu_window[10, -1], np.r_[traj.imu.acc[k - 1], traj.imu.gyro[k - 1]])
    assert traj.imu.t[k - 1] <= traj.dvl.t[10] < traj.imu.t[k]


def sim_data(numbers, seed):
    out = []
    for n in numbers:
        traj = simulate_trajectory(n, SimConfig(duration_s=200.0, gt_samples=200))
        beams = simulate_beams(traj.dvl.v, 0.011, 0.0, 0.02, np.random.default_rng([seed, n]))
        out.append((beams, traj.dvl.v, build_context(traj, beams)))
    return out


@pytest.fixture(scope="module")
def trained():
    from dvlprob.data.context import Context

    train = sim_data(range(1, 7), 0)
    # 40 epochs at lr 2e-2 (1.4 s) remove as much of the bias as 150 at 1e-2 (8.5 s): z's RMSE 0.33x
    # LS's against 0.35x, the norm 0.85x against 0.89x
    cfg = BeamsNetConfig(trainer=TrainerConfig(lr=2e-2, iterations=40, batch_size=128, val_fraction=0.15, patience=30))
    b = np.concatenate([x for x, _, _ in train])
    v = np.concatenate([x for _, x, _ in train])
    c = Context.concat([x for _, _, x in train])
    return BeamsNet(**vars(cfg)).fit(b, v, c), (b, v, c), cfg


def test_beamsnet_learns_to_remove_the_beam_bias(trained):
    net, _, _ = trained
    (beams, v, ctx), = sim_data([9], 1)
    v_hat, cov = net.predict(beams, ctx)
    ls = least_squares(beams, janus_matrix()).velocity
    err, ls_err = np.sqrt(np.mean((v_hat - v) ** 2, 0)), np.sqrt(np.mean((ls - v) ** 2, 0))
    assert err[2] < 0.8 * ls_err[2]  # the common beam bias lands on z for LS (b / cos theta)
    assert np.linalg.norm(err) < np.linalg.norm(ls_err)
    # the constant R is the validation residual covariance: about the size of the test error
    np.testing.assert_allclose(np.sqrt(np.diag(cov[0])), err, rtol=0.5)
    assert net.history.best_epoch >= 0 and len(net.history.val_loss) == len(net.history.loss)


# Two fits with the same seed run the same arithmetic, but oneDNN/MKL pick their vector paths by buffer
# alignment, so sums may round differently between runs (seen on CI: 4e-16 m/s apart). Reproducible
# means equal to rounding; another seed moves the prediction by orders of magnitude more.
REPRODUCIBLE_RTOL = 1e-9


#: Epochs of the reproducibility fits: the same seed must give the same arithmetic at every
#: epoch, so a short run (each of its epochs shuffles, drops out and steps as a long one) shows it.
REPRODUCIBLE_EPOCHS = 10


def test_beamsnet_is_reproducible_and_round_trips(trained, tmp_path):
    """Two fits with one seed agree to rounding, another seed does not (``REPRODUCIBLE_EPOCHS``
    each); the trained net saves and loads bit for bit."""
    net, (b, v, c), cfg = trained
    short = dataclasses.replace(cfg, trainer=dataclasses.replace(cfg.trainer, iterations=REPRODUCIBLE_EPOCHS))
    first = BeamsNet(**vars(short)).fit(b, v, c).predict(b[:50], c[:50])[0]
    again = BeamsNet(**vars(short)).fit(b, v, c)
    np.testing.assert_allclose(again.predict(b[:50], c[:50])[0], first, rtol=REPRODUCIBLE_RTOL, atol=0)
    other = BeamsNet(**vars(dataclasses.replace(short, trainer=dataclasses.replace(short.trainer, seed=1)))).fit(b, v, c)
    assert np.abs(other.predict(b[:50], c[:50])[0] - first).max() > 1e6 * REPRODUCIBLE_RTOL * np.abs(first).max()
    v_hat = net.predict(b[:50], c[:50])[0]
    net.save(tmp_path / "bn.pt")
    loaded = BeamsNet().load(tmp_path / "bn.pt")
    for name, w in net.net.state_dict().items():
        torch.testing.assert_close(loaded.net.state_dict()[name], w, rtol=0, atol=0)
    np.testing.assert_allclose(loaded.predict(b[:50], c[:50])[0], v_hat, rtol=REPRODUCIBLE_RTOL, atol=0)
    np.testing.assert_array_equal(loaded.R, net.R)


def test_beamsnet_needs_a_context():
    with pytest.raises(ValueError, match="context"):
        BeamsNet().fit(np.zeros((10, 4)), np.zeros((10, 3)))

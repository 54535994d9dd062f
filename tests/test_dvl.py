import numpy as np
import pytest

from dvlprob.dvl import janus_matrix, least_squares, simulate_beams


def test_janus_matrix_hand_computed():
    s, c, h = np.sin(np.deg2rad(20)), np.cos(np.deg2rad(20)), np.sqrt(0.5)
    expected = np.array([[h * s, h * s, c], [-h * s, h * s, c], [-h * s, -h * s, c], [h * s, -h * s, c]])
    np.testing.assert_allclose(janus_matrix(20.0), expected, atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(janus_matrix(30.0), axis=1), 1.0)


def test_janus_matrix_rejects_bad_pitch():
    with pytest.raises(ValueError, match="beam pitch"):
        janus_matrix(90.0)


def test_ls_inverts_noise_free_beams():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(500, 3))
    T = janus_matrix()
    sol = least_squares(v @ T.T, T)
    np.testing.assert_allclose(sol.velocity, v, atol=1e-12)
    assert sol.n_insufficient == 0


@pytest.mark.parametrize("beam", range(4))
def test_ls_with_one_beam_masked(beam):
    rng = np.random.default_rng(1)
    v = rng.normal(size=(50, 3))
    T = janus_matrix()
    beams = v @ T.T
    beams[:, beam] = 123.0  # garbage on the masked beam must not leak into the solution
    mask = np.ones_like(beams, dtype=bool)
    mask[:, beam] = False
    np.testing.assert_allclose(least_squares(beams, T, mask).velocity, v, atol=1e-12)
    beams[:, beam] = np.nan  # a NaN beam counts as invalid too
    np.testing.assert_allclose(least_squares(beams, T).velocity, v, atol=1e-12)


def test_ls_too_few_beams_gives_nan_and_count():
    T = janus_matrix()
    v = np.array([[1.0, 0.2, 0.1]] * 4)
    beams = v @ T.T
    beams[1, :2] = np.nan
    beams[3, 1:] = np.nan
    sol = least_squares(beams, T)
    assert sol.n_insufficient == 2
    assert np.isnan(sol.velocity[[1, 3]]).all()
    np.testing.assert_allclose(sol.velocity[[0, 2]], v[[0, 2]], atol=1e-12)


def test_error_model_bias_and_noise_statistics():
    n, bias, std = 200_000, np.array([0.001, 0.005, -0.003, 0.011]), 0.02
    v = np.tile([1.5, -0.1, 0.05], (n, 1))
    T = janus_matrix()
    beams = simulate_beams(v, bias, 0.0, std, np.random.default_rng(2), T)
    err = beams - v @ T.T
    np.testing.assert_allclose(err.mean(0), bias, atol=5 * std / np.sqrt(n))
    np.testing.assert_allclose(err.std(0), std, rtol=0.01)
    assert abs(np.corrcoef(err.T)[0, 1]) < 0.01  # independent beams


def test_error_model_scale_factor_and_scalar_bias():
    T = janus_matrix()
    v = np.array([[2.0, 0.5, -0.1]])
    beams = simulate_beams(v, 0.011, 0.01, 0.0, np.random.default_rng(0), T)
    np.testing.assert_allclose(beams, (v * 1.01) @ T.T + 0.011)
    # a common bias on all four Janus beams is seen by LS only on z, as b / cos(theta)
    np.testing.assert_allclose(least_squares(beams, T).velocity - v * 1.01,
                               [[0.0, 0.0, 0.011 / np.cos(np.deg2rad(20))]], atol=1e-12)

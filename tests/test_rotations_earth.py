import numpy as np

from dvlprob import earth
from dvlprob.rotations import dcm_to_euler, euler_rates_to_body_rate, euler_to_dcm, rotvec_to_dcm, skew


def test_euler_dcm_round_trip_and_orthonormal():
    rng = np.random.default_rng(0)
    e = np.column_stack([rng.uniform(-1, 1, 100), rng.uniform(-1.4, 1.4, 100), rng.uniform(-3, 3, 100)])
    C = euler_to_dcm(e)
    np.testing.assert_allclose(C @ np.swapaxes(C, -1, -2), np.broadcast_to(np.eye(3), C.shape), atol=1e-14)
    np.testing.assert_allclose(dcm_to_euler(C), e, atol=1e-12)


def test_rotvec_matches_euler_for_a_pure_yaw_and_small_angles():
    np.testing.assert_allclose(rotvec_to_dcm(np.array([0, 0, 0.7])), euler_to_dcm(np.array([0, 0, 0.7])), atol=1e-15)
    phi = np.array([1e-10, -2e-10, 3e-10])
    np.testing.assert_allclose(rotvec_to_dcm(phi), np.eye(3) + skew(phi), atol=1e-19)


def test_body_rate_matches_numerical_dcm_derivative():
    e, de, h = np.array([0.1, -0.2, 1.0]), np.array([0.03, -0.02, 0.05]), 1e-6
    Cdot = (euler_to_dcm(e + h * de) - euler_to_dcm(e - h * de)) / (2 * h)
    W = euler_to_dcm(e).T @ Cdot  # = [w_nb^b x]
    np.testing.assert_allclose([W[2, 1], W[0, 2], W[1, 0]], euler_rates_to_body_rate(e, de), atol=1e-9)


def test_normal_gravity_known_values():
    # WGS-84 normal gravity: 9.7803253 m/s^2 at the equator, 9.8321849 at the poles
    np.testing.assert_allclose(earth.gravity(np.array(0.0), np.array(0.0)), 9.7803253359, rtol=1e-9)
    np.testing.assert_allclose(earth.gravity(np.array(np.pi / 2), np.array(0.0)), 9.8321849378, rtol=1e-8)
    # free-air gradient about -3.086e-6 s^-2
    dg = earth.gravity(np.array(0.5), np.array(100.0)) - earth.gravity(np.array(0.5), np.array(0.0))
    np.testing.assert_allclose(dg / 100.0, -3.086e-6, rtol=0.01)


def test_cross_and_rotate_match_numpy():
    from dvlprob.rotations import cross, rotate

    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    np.testing.assert_allclose(cross(a, b), np.cross(a, b), atol=1e-15)
    np.testing.assert_allclose(cross(a[0], b), np.cross(a[0], b), atol=1e-15)
    np.testing.assert_allclose(rotate(a, b), np.einsum("kij,kj->ki", rotvec_to_dcm(a), b), atol=1e-14)
    np.testing.assert_allclose(rotate(1e-12 * a, b), b + np.cross(1e-12 * a, b), atol=1e-15)


def test_left_jacobian_maps_a_rotation_vectors_change_onto_the_rotation():
    """``Exp(theta + d) Exp(theta)^T = Exp(J_l(theta) d)`` to first order: central differences of
    ``log_so3`` against ``left_jacobian``, batched, above and below the series' angle (where
    (t - sin t) / t^3 would lose digits), and the identity at zero."""
    from dvlprob.rotations import SERIES_MAX_ANGLE, left_jacobian, log_so3

    rng = np.random.default_rng(4)
    theta = np.concatenate([rng.normal(size=(4, 3)) * 0.8, rng.normal(size=(4, 3)) * 0.3 * SERIES_MAX_ANGLE])
    h = 1e-6
    for J, t in zip(left_jacobian(theta), theta):
        diff = [log_so3(rotvec_to_dcm(t + e) @ rotvec_to_dcm(t - e).T) / (2 * h) for e in np.eye(3) * h]
        np.testing.assert_allclose(J, np.column_stack(diff), atol=1e-9)
    np.testing.assert_array_equal(left_jacobian(np.zeros(3)), np.eye(3))

"""The receive checks every link makes: the quaternion conversion agrees with scipy's (an agent process does not
import scipy), and unit vectors, quaternions and rotations are refused with the field named."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from agent.links.receive_checks import check_rotation, check_unit_quaternion, check_unit_vectors, rotation_from_wxyz
from transport.messages import RejectedMessage


def test_rotation_from_wxyz_matches_scipy_and_normalises():
    rng = np.random.default_rng(7)
    for _ in range(200):
        q = rng.normal(size=4)
        q *= rng.uniform(0.6, 1.4) / np.linalg.norm(q)
        w, x, y, z = q
        np.testing.assert_allclose(rotation_from_wxyz(tuple(q)), Rotation.from_quat([x, y, z, w]).as_matrix(),
                                   atol=1e-12)


def test_rotation_from_wxyz_rejects_a_non_unit_quaternion():
    with pytest.raises(RejectedMessage, match="norm"):
        rotation_from_wxyz((2.0, 0.0, 0.0, 0.0))


@pytest.mark.parametrize("check, good, bad, field", [
    (lambda v, f: check_unit_quaternion(v, f), (0.6, 0.8, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), "Msg.quaternion_wxyz"),
    (lambda v, f: check_unit_vectors([(1, 0, 0), v], f, tolerance=1e-3), (0.6, 0.8, 0.0), (0.6, 0.81, 0.0),
     "Msg.bearing"),
    (lambda v, f: check_unit_vectors([v], f, tolerance=1e-3), (0.0, 0.0, 1.0), (float("nan"), 0.0, 1.0),
     "Msg.bearing"),
    (lambda v, f: check_rotation(v, f), tuple(np.eye(3).ravel()), (2.0, 0, 0, 0, 1, 0, 0, 0, 1), "Msg.mount"),
])
def test_each_check_passes_good_values_and_names_the_field_of_bad_ones(check, good, bad, field):
    check(good, field)
    with pytest.raises(RejectedMessage, match=field.replace(".", r"\.")):
        check(bad, field)


def test_quaternion_wxyz_inverts_rotation_from_wxyz_over_random_rotations_and_keeps_w_non_negative():
    from scipy.spatial.transform import Rotation
    from agent.links.receive_checks import quaternion_wxyz, rotation_from_wxyz
    for rotation in Rotation.random(500, random_state=3).as_matrix():
        q = quaternion_wxyz(rotation)
        assert q[0] >= 0.0 and abs(sum(v * v for v in q) - 1.0) < 1e-12
        assert np.allclose(rotation_from_wxyz(q), rotation, atol=1e-9)
    assert np.allclose(quaternion_wxyz(np.diag([1.0, -1.0, -1.0])), (0.0, 1.0, 0.0, 0.0))  # w = 0: the x branch

"""sim_vehicle's own quaternion conversion agrees with scipy's (the agent process no longer imports scipy)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sim.sim_vehicle import rotation_from_wxyz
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

"""One check per kind of input: every stage refuses a bad pose or joint vector alike, with
one tolerance and an InputError naming the argument."""

import numpy as np
import pytest

from arm_nbv import motion, reach
from arm_nbv.errors import ArmNbvError, InputError
from arm_nbv.geometry import pose_matrix
from arm_nbv.robot import Robot
from arm_nbv.sim import SimError, SimInputError
from arm_nbv.validation import (LIMIT_TOL, ROTATION_TOL, check_joint_vector, check_pose_array, check_poses, check_q,
                                limit_violation)


@pytest.fixture(scope="module")
def ur5():
    return Robot("ur5")


def _skewed(eps):
    """A camera pose in front of the UR5 whose rotation block is off orthonormal by about ``eps``."""
    T = pose_matrix((0.5, 0.0, 0.4), (np.pi, 0.0, 0.0))
    T[0, 1] += eps
    return T


def test_one_rotation_tolerance_for_the_scorer_and_the_reach_filter(ur5):
    inside, outside = _skewed(0.5 * ROTATION_TOL), _skewed(5 * ROTATION_TOL)
    assert check_poses("candidate_poses", inside, ur5).shape == (1, 4, 4)
    assert len(reach.filter(ur5, inside[None], ur5.home)) == 1  # taken by both, not by one only
    with pytest.raises(InputError, match="not orthonormal") as err:
        check_poses("candidate_poses", outside, ur5)
    assert err.value.argument == "candidate_poses"
    with pytest.raises(InputError, match="not orthonormal") as err:
        reach.filter(ur5, outside[None], ur5.home)
    assert err.value.argument == "candidate_poses"


def test_a_reflection_and_a_bad_last_row_are_refused_in_the_reach_filter_too(ur5):
    mirrored = np.diag([1.0, 1.0, -1.0, 1.0]) @ pose_matrix((0.5, 0.0, 0.4))
    with pytest.raises(InputError, match="reflection"):
        reach.filter(ur5, mirrored[None], ur5.home)
    transposed = pose_matrix((0.5, 0.0, 0.4)).T
    with pytest.raises(InputError, match="looks transposed"):
        reach.solve_ik(ur5, transposed, ur5.home)
    assert check_pose_array("poses", np.zeros((0, 4, 4))).shape == (0, 4, 4)


@pytest.mark.parametrize("call, argument, error", [
    (lambda r, q: r.camera_pose(q), "q", InputError),
    (lambda r, q: reach.filter(r, pose_matrix((0.5, 0.0, 0.4))[None], q), "q_now", InputError),
    (lambda r, q: motion.plan(r, q, r.home, (), motion.load_motion_settings()), "q_start", motion.MotionInputError),
    (lambda r, q: check_q("q", q, r, SimInputError), "q", SimInputError),
])
def test_every_stage_checks_a_joint_vector_alike(ur5, call, argument, error):
    for bad, match in ((np.zeros(5), "expected 6 joint values .*shoulder_pan_joint"),
                       (np.full(6, np.nan), "the 6 joint values must be finite")):
        with pytest.raises(error, match=match) as err:
            call(ur5, bad)
        assert isinstance(err.value, InputError) and isinstance(err.value, ArmNbvError)
        assert err.value.argument == argument
    assert issubclass(SimInputError, SimError)


def test_joint_vectors_and_limits():
    assert check_joint_vector("q", [[1.0, 2.0]], 2).tolist() == [1.0, 2.0]
    with pytest.raises(InputError, match="expected 3 joint values"):
        check_joint_vector("q", "abc", 3)


def test_limit_violation_names_the_joint_with_one_tolerance(ur5):
    q = ur5.home.copy()
    assert limit_violation(ur5, q) == "" and ur5.within_limits(q)
    q[2] = ur5.upper[2] + 0.5 * LIMIT_TOL
    assert limit_violation(ur5, q) == "" and ur5.within_limits(q)
    q[2] = ur5.upper[2] + 0.01
    assert limit_violation(ur5, q).startswith(f"{ur5.joint_names[2]} = ") and not ur5.within_limits(q)

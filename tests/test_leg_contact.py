"""The leg model's kinematics and ground contact: a foot resting on the ground carries the
weight it supports, on MJX and on C MuJoCo."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from diffsim import Drive, Joint
from diffsim.leg import _model
from diffsim.leg._leg_joints import SMOOTHING_VELOCITY, LegJoints, joint_torque, with_joints
from diffsim.leg._mjx_model import leg_mjx_model
from diffsim.leg._model import ANKLE, HIP, KNEE, PELVIS_Z

WEIGHT = _model.BODY_MASS * _model.GRAVITY


def test_winter_segments_for_75_kg():
    assert _model.THIGH.mass == pytest.approx(7.5)
    assert _model.SHANK.mass == pytest.approx(3.4875)
    assert _model.FOOT.mass == pytest.approx(1.0875)
    m = _model.leg_model()
    assert float(np.sum(m.body_mass)) == pytest.approx(_model.BODY_MASS)
    shank = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "shank")
    assert m.body_inertia[shank][1] == pytest.approx(3.4875 * (0.302 * 0.4305) ** 2, rel=1e-5)


def test_forward_kinematics_matches_mujoco():
    m = _model.leg_model()
    d = mujoco.MjData(m)
    for hip, knee, ankle in [(0.3, 0.4, 0.1), (-0.2, 1.0, -0.3), (0.0, 0.0, 0.0)]:
        d.qpos[:] = [0.0, 0.0, hip, knee, ankle]
        mujoco.mj_forward(m, d)
        heel, toe = _model.sole_points(hip, knee, ankle)
        hip_xyz = d.xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "thigh")]
        for name, point in (("heel", heel), ("toe", toe)):
            centre = d.geom_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)]
            # The sole point lies one radius below the sphere centre along the foot's normal.
            pitch = -(hip - knee) - ankle
            expected_x = point[0] + _model.CONTACT_RADIUS * np.sin(pitch)
            expected_z = point[1] + _model.CONTACT_RADIUS * np.cos(pitch)
            assert centre[0] - hip_xyz[0] == pytest.approx(expected_x, abs=1e-9)
            assert centre[2] - hip_xyz[2] == pytest.approx(expected_z, abs=1e-9)


def _standing_pose():
    """Foot flat (ankle = knee - hip) with the sole on the ground."""
    hip, knee = 0.05, 0.15
    ankle = knee - hip
    heel, _ = _model.sole_points(hip, knee, ankle)
    z = -heel[1] - _model.leg_length()
    return np.array([0.0, z, hip, knee, ankle])


GAINS = np.array([1e6, 0.0, 4e5, 2e4, 2e4])
DAMPING = np.array([6e4, 0.0, 1e4, 400.0, 100.0])


def _stand(qpos0, steps=600):
    """Hold pelvis x, hip, knee and ankle by stiff PD; the pelvis height is free."""
    model = leg_mjx_model(1e-3)
    with jax.numpy_dtype_promotion("standard"):
        data = mjx.make_data(model).replace(qpos=jnp.asarray(qpos0))
    target = jnp.asarray(qpos0)
    gains, damping = jnp.asarray(GAINS), jnp.asarray(DAMPING)

    def step(data, _):
        force = gains * (target - data.qpos) - damping * data.qvel
        data = mjx.step(model, data.replace(qfrc_applied=force))
        return data, data.qfrc_constraint[PELVIS_Z]

    with jax.numpy_dtype_promotion("standard"):  # MJX mixes bool and float
        return jax.jit(lambda d: jax.lax.scan(step, d, None, length=steps))(data)


def test_resting_foot_carries_the_supported_weight():
    data, grf = _stand(_standing_pose())
    grf = np.asarray(grf)
    # The whole 75 kg ride on the free vertical slide: the ground carries all of it.
    assert np.mean(grf[-200:]) == pytest.approx(WEIGHT, rel=0.01)
    assert np.std(grf[-200:]) < 0.01 * WEIGHT
    # C MuJoCo's own contact-force reading of the settled state agrees.
    m = _model.leg_model()
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(data.qpos)
    d.qvel[:] = np.asarray(data.qvel)
    d.qfrc_applied[:] = GAINS * (_standing_pose() - d.qpos) - DAMPING * d.qvel
    mujoco.mj_forward(m, d)
    total = 0.0
    force = np.zeros(6)
    for i in range(d.ncon):
        mujoco.mj_contactForce(m, d, i, force)
        total += force[0] * d.contact[i].frame[2]  # normal force x normal's z
    assert total == pytest.approx(WEIGHT, rel=0.02)


def test_joint_models_enter_the_mjx_model():
    knee = Joint(inertia=0.01, damping=0.4, drive=Drive(gear_ratio=22.0, motor_inertia=1e-4))
    ankle = Joint(inertia=0.0, damping=1.5)
    model = with_joints(leg_mjx_model(1e-3), LegJoints(knee, ankle))
    assert float(model.dof_armature[KNEE]) == pytest.approx(0.01 + 22.0**2 * 1e-4)
    assert float(model.dof_armature[ANKLE]) == 0.0
    assert float(model.dof_damping[ANKLE]) == pytest.approx(1.5)
    assert float(model.dof_armature[HIP]) == _model.PRESCRIBED_ARMATURE["hip"]


def test_leg_coulomb_is_a_smoothed_steady_state_curve():
    joint = Joint(inertia=0.0, coulomb=0.8, friction="coulomb", drive=Drive(torque_limit=50.0))
    v = jnp.array([-1.0, -SMOOTHING_VELOCITY, 0.0, 0.01, 1.0])
    command, passive = jax.vmap(lambda v: joint_torque(joint, 80.0, 0.0, v))(v)
    np.testing.assert_allclose(command, 50.0)  # saturated by Joint.saturate
    np.testing.assert_allclose(passive, -0.8 * np.tanh(np.asarray(v) / SMOOTHING_VELOCITY))
    grad = jax.grad(lambda v: joint_torque(joint, 0.0, 0.0, v)[1])(0.0)
    assert np.isfinite(float(grad))
    assert float(grad) == pytest.approx(-0.8 / SMOOTHING_VELOCITY)

"""Identification from walking: the knee's equation of motion isolated from a simulated walk
(identify/_walking.py), and `diffsim identify walk.mcap swing.mcap` recovering the knee's
damping and Coulomb friction."""

import json

import numpy as np
import pytest

from diffsim import InputError, Trial
from diffsim.leg import elery_joints, simulate_walking
from diffsim.leg._leg_joints import SMOOTHING_VELOCITY
from identify._walking import expand, joint_trials, link_inertia

DAMPING, COULOMB = 0.8, 1.5  # the walk's knee [N m s/rad], [N m]
REFLECTED = 0.0696  # Elery et al.'s drive [kg m^2]


@pytest.fixture(scope="module")
def walk():
    joints = elery_joints(damping=DAMPING, coulomb=COULOMB)
    return simulate_walking(speed=1.1, strides=1, joints=joints).trials[0]


def test_isolated_knee_equation_is_exact_in_swing(walk):
    # tau_eff = (J_link + J_reflected) ddq + b dq + F tanh(dq / v_s) must hold to rounding:
    # least squares over the swing gives back the simulated joint's parameters.
    swings = joint_trials(walk, "knee")
    assert len(swings) == 1 and swings[0].duration > 0.2
    h = walk.sample_period
    q, tau = swings[0]["position"], swings[0]["torque"]
    v = np.diff(q) / h  # v[k - 1]: the velocity at sample k (MuJoCo's Euler step)
    a = np.diff(v) / h  # a[k - 1]: the acceleration at sample k
    rows = np.stack([a, v[:-1], np.tanh(v[:-1] / SMOOTHING_VELOCITY)], axis=-1)
    x, *_ = np.linalg.lstsq(rows, tau[1:-1], rcond=None)
    # MuJoCo's Euler step takes joint damping implicitly, b dq_{k+1} = b (dq_k + h ddq_k),
    # which shows here as an extra h b of inertia.
    truth = [link_inertia("knee") + REFLECTED + h * DAMPING, DAMPING, COULOMB]
    np.testing.assert_allclose(x, truth, rtol=1e-6)
    assert np.ptp(tau) > 50.0  # the interaction torque is large: the test is not vacuous
    assert swings[0].metadata["gravity"] is False


def test_link_inertia_is_the_shank_and_foot_about_the_knee():
    from diffsim.leg._model import FOOT, SHANK

    # Parallel axis: shank about the knee plus the foot about the knee (its COM ~ the shank
    # length below, a little forward); within 5 % of the hand sum.
    shank = SHANK.inertia + SHANK.mass * SHANK.com**2
    foot = FOOT.inertia + FOOT.mass * (SHANK.length + 0.03) ** 2
    assert link_inertia("knee") == pytest.approx(shank + foot, rel=0.05)
    assert link_inertia("ankle") < link_inertia("knee") / 10


def test_other_trials_pass_through_and_bad_walks_are_input_errors(walk):
    other = Trial(
        "swing", "free_swing", "rotary", walk.time, {"position": walk.channels["knee.position"]}
    )
    assert expand([other]) == [other]
    channels = {k: c for k, c in walk.channels.items() if k != "pelvis_z.position"}
    broken = Trial("walk", "walking", "rotary", walk.time, channels)
    with pytest.raises(InputError, match="pelvis_z.position"):
        joint_trials(broken)
    with pytest.raises(InputError, match="joint .hip."):
        joint_trials(walk, "hip")


@pytest.mark.slow
def test_cli_identifies_knee_friction_from_walking_and_a_free_swing(tmp_path):
    from diffsim._cli import main

    inertia = link_inertia("knee") + REFLECTED
    model = {
        "version": 1,
        "joint": "rotary",
        "friction": "coulomb",
        "parameters": {
            "inertia": {"value": inertia},
            "damping": {"value": DAMPING},
            "coulomb": {"value": COULOMB},
            "gravity": {"value": 11.0},
        },
    }
    (tmp_path / "knee.json").write_text(json.dumps(model))
    d = str(tmp_path)
    knee = f"{d}/knee.json"
    walking = ["simulate", "--model", knee, "--trial", "walking", "--strides", "3"]
    assert main([*walking, "-o", f"{d}/walk.mcap"]) == 0
    assert (
        main(["simulate", "--model", knee, "--trial", "free_swing", "-o", f"{d}/swing.mcap"]) == 0
    )
    args = ["identify", f"{d}/walk.mcap", f"{d}/swing.mcap", "--friction", "coulomb"]
    assert main([*args, "--joint", "knee", "-o", f"{d}/m.json"]) == 0
    fitted = {
        k: v["value"]
        for k, v in json.loads((tmp_path / "m.json").read_text())["parameters"].items()
    }
    assert fitted["damping"] == pytest.approx(DAMPING, rel=0.05)
    assert fitted["coulomb"] == pytest.approx(COULOMB, rel=0.05)
    assert fitted["inertia"] == pytest.approx(inertia, rel=0.05)

"""`diffsim export MODEL.json` end to end: MJCF into a robot, URDF, ranges, and bad input."""

import json
import math
import shlex
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from diffsim._cli import main

# Two links on hinges about y; the elbow driven by a geared motor. Link 2: a 0.8 kg point-like
# mass at 0.25 m from the elbow with 2e-3 kg m^2 about its centre of mass.
TWO_LINK = """<mujoco model="two_link">
  <compiler angle="radian"/>
  <option timestep="0.0005"/>
  <worldbody>
    <body name="upper">
      <joint name="shoulder" type="hinge" axis="0 1 0" damping="0.1"/>
      <inertial pos="0 0 -0.15" mass="1.2" diaginertia="0.01 0.01 0.01"/>
      <body name="lower" pos="0 0 -0.3">
        <joint name="elbow" type="hinge" axis="0 1 0" range="-2 2" armature="0.001"/>
        <inertial pos="0 0 -0.25" mass="0.8" diaginertia="0.002 0.002 0.002"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder_motor" joint="shoulder" gear="1"/>
    <motor name="elbow_motor" joint="elbow" gear="2"/>
  </actuator>
</mujoco>
"""
ELBOW_OWN = 0.002 + 0.8 * 0.25**2  # link 2 about the elbow (closed form), kg m^2

MODEL = {
    "version": 1, "joint": "rotary", "friction": "stribeck",
    "parameters": {
        "inertia": {"value": 0.09, "unit": "kg m^2", "std": 0.002},
        "damping": {"value": 0.3, "unit": "N m s/rad", "std": 0.02},
        "coulomb": {"value": 0.25, "unit": "N m", "std": 0.01},
        "static": {"value": 0.4, "unit": "N m", "std": 0.03},
        "stribeck_velocity": {"value": 0.05, "unit": "rad/s", "std": 0.01},
        "torque_limit": {"value": 8.0, "unit": "N m"},
    },
    "free": ["inertia", "damping", "coulomb", "static", "stribeck_velocity"],
    "correlation": [[1, 0, 0, 0, 0], [0, 1, -0.9, 0, 0], [0, -0.9, 1, 0, 0],
                    [0, 0, 0, 1, 0], [0, 0, 0, 0, 1]],
}  # fmt: skip


def _run(command, capsys):
    code = main(shlex.split(command))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def files(tmp_path):
    (tmp_path / "robot.xml").write_text(TWO_LINK)
    (tmp_path / "model.json").write_text(json.dumps(MODEL))
    return tmp_path


def _arrays(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    out = {}
    for name in dir(model):
        if name.startswith("_"):
            continue
        value = getattr(model, name)
        if isinstance(value, np.ndarray):
            out[name] = value.copy()
    return out


def test_into_mjcf_changes_only_the_named_joint_and_its_actuator(files, capsys):
    out = files / "out.xml"
    code, _, err = _run(
        f"export {files}/model.json --into {files}/robot.xml --joint elbow -o {out}", capsys
    )
    assert code == 0, err
    assert "static friction 0.4 N m above Coulomb 0.25" in err  # Stribeck: named, not dropped
    before = mujoco.MjModel.from_xml_string(TWO_LINK)
    after = mujoco.MjModel.from_xml_path(str(out))
    dof, motor = before.joint("elbow").dofadr[0], before.actuator("elbow_motor").id
    # What the edit sets, at its index; and what MuJoCo derives from the inertia at compile.
    set_fields = {"dof_armature": dof, "dof_damping": dof, "dof_frictionloss": dof,
                  "dof_solref": dof, "actuator_forcerange": motor, "actuator_ctrlrange": motor,
                  "actuator_forcelimited": motor, "actuator_ctrllimited": motor}  # fmt: skip
    derived = {"dof_invweight0", "dof_M0", "body_invweight0", "actuator_acc0", "tendon_invweight0"}
    a, b = _arrays(before), _arrays(after)
    assert a.keys() == b.keys()
    # MuJoCo's XML writer (MjSpec.to_xml) prints 6 significant digits: a value with more
    # (a range in degrees, written back in radians) comes back equal to 1e-6, not to the bit.
    same = lambda x, y: x.shape == y.shape and np.allclose(x, y, rtol=2e-6, atol=1e-12)
    changed = {n for n in a if not same(a[n], b[n])}
    assert changed - derived <= set(set_fields), changed - derived - set(set_fields)
    for name, index in set_fields.items():
        rows_a, rows_b = np.delete(a[name], index, axis=0), np.delete(b[name], index, axis=0)
        assert same(rows_a, rows_b), name  # the other joint's, actuator's rows
    # The joint-space inertia about the elbow is now the identified one (closed form ELBOW_OWN
    # plus the new armature), damping and friction as identified; limit at the gear's side.
    assert after.dof_armature[dof] == pytest.approx(0.09 - ELBOW_OWN, rel=1e-5)
    assert (after.dof_damping[dof], after.dof_frictionloss[dof]) == (0.3, 0.25)
    assert list(after.actuator_forcerange[motor]) == [-4.0, 4.0]  # 8 N m / gear 2
    assert after.actuator_gear[motor][0] == 2.0
    data = mujoco.MjData(after)
    mujoco.mj_forward(after, data)
    full = np.zeros((after.nv, after.nv))
    mujoco.mj_fullM(after, data, full)
    assert full[dof, dof] == pytest.approx(0.09, rel=1e-5)


def test_shoulder_inertia_depends_on_the_elbow_and_says_so(files, capsys):
    code, _, err = _run(f"export {files}/model.json --into {files}/robot.xml --joint shoulder "
                        f"-o {files}/out.xml", capsys)  # fmt: skip
    assert code == 0
    # Both links about the shoulder: 0.037 + 0.002 + 0.8 |r|^2, |r|^2 = 0.1525 + 0.15 cos(elbow):
    # 0.111 kg m^2 at the elbow's limit of 2 rad to 0.281 straight (qpos0).
    assert "moves from 0.11" in err and "to 0.28" in err and "downstream joints' angles" in err
    assert "exceeds the identified" in err  # 0.09 < the robot's 0.45 at qpos0: armature 0


@pytest.mark.parametrize(
    "robot, joint, expected",
    [("robot.xml", "knee", "no hinge or slide joint 'knee'; its hinge and slide joints are: "
      "shoulder, elbow"), ("broken.xml", "elbow", "MuJoCo cannot load it"),
     ("slider.xml", "rail", "joint 'rail' is prismatic but the model is a rotary joint"),
     ("absent.xml", "elbow", "no such file")],
)  # fmt: skip
def test_bad_robot_or_joint_is_one_line_exit_2(files, capsys, robot, joint, expected):
    (files / "broken.xml").write_text("<mujoco><worldbody><body><joint type='ball'")
    (files / "slider.xml").write_text(
        TWO_LINK.replace('"elbow" type="hinge"', '"rail" type="slide"').replace(
            'joint="elbow"', 'joint="rail"'
        )
    )
    out = files / "out.xml"
    code, _, err = _run(
        f"export {files}/model.json --into {files}/{robot} --joint {joint} -o {out}", capsys
    )
    assert code == 2 and expected in err and str(files / robot) in err
    assert len(err.strip().splitlines()) == 1 and not out.exists()


def test_standalone_mjcf_names_what_mujoco_cannot_hold(files, capsys):
    out = files / "joint.xml"
    code, _, err = _run(f"export {files}/model.json -o {out}", capsys)
    assert code == 0
    text = out.read_text()
    assert "NOT EXACT: static friction 0.4 N m above Coulomb 0.25" in text and "Stribeck" in err
    model = mujoco.MjModel.from_xml_string(text)
    # The body's inertia about the axis plus armature is the identified inertia.
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    assert data.M[0] == pytest.approx(0.09, rel=1e-5)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert model.opt.timestep == pytest.approx(1e-4)  # 1 kHz, 10 substeps
    code, _, err = _run(f"export {files}/model.json -o {out}", capsys)
    assert code == 2 and "exists; pass --force" in err


def test_urdf_standalone_and_into(files, capsys):
    code, _, err = _run(f"export {files}/model.json --urdf -o {files}/joint.urdf.xml", capsys)
    assert code == 0 and "Stribeck" in err
    joint = ET.parse(files / "joint.urdf.xml").getroot().find("joint")
    assert joint.find("dynamics").attrib == {"damping": "0.3", "friction": "0.25"}
    assert float(joint.find("limit").get("effort")) == 8.0
    robot = files / "robot.urdf"
    robot.write_text("""<?xml version="1.0"?>
<robot name="r">
  <!-- the user's comment -->
  <link name="a"/><link name="b"/><link name="c"/>
  <joint name="hip" type="revolute"><parent link="a"/><child link="b"/>
    <limit lower="-1" upper="1" effort="50" velocity="3"/><dynamics damping="0.7"/></joint>
  <joint name="knee" type="revolute"><parent link="b"/><child link="c"/>
    <limit lower="0" upper="2" effort="40" velocity="5"/></joint>
</robot>
""")
    code, _, err = _run(
        f"export {files}/model.json --into {robot} --joint knee -o {files}/out.urdf", capsys
    )
    assert code == 0 and "URDF has no armature" in err
    before, after = ET.parse(robot).getroot(), ET.parse(files / "out.urdf").getroot()
    knee = after.find("joint[@name='knee']")
    assert knee.find("dynamics").attrib == {"damping": "0.3", "friction": "0.25"}
    assert knee.find("limit").attrib == {
        "lower": "0",
        "upper": "2",
        "effort": "8.0",
        "velocity": "5",
    }
    assert ET.tostring(after.find("joint[@name='hip']")) == ET.tostring(
        before.find("joint[@name='hip']")
    )
    assert "the user's comment" in (files / "out.urdf").read_text()
    code, _, err = _run(
        f"export {files}/model.json --into {robot} --joint ankle -o {files}/x.urdf", capsys
    )
    assert code == 2 and "those present are: hip, knee" in err


def test_ranges_least_squares_normal_approximation(files, capsys):
    out = files / "ranges.json"
    code, _, err = _run(f"export {files}/model.json --ranges 0.9 -o {out}", capsys)
    assert code == 0 and "damping and coulomb (-0.90)" in err
    ranges = json.loads(out.read_text())["parameters"]
    z = 1.6448536269514722  # the standard normal's 95th percentile
    assert ranges["damping"]["low"] == pytest.approx(0.3 - z * 0.02, rel=1e-12)
    assert ranges["damping"]["high"] == pytest.approx(0.3 + z * 0.02, rel=1e-12)
    assert ranges["damping"]["mujoco"]["field"] == "dof_damping"
    assert ranges["damping"]["correlation"]["coulomb"] == -0.9
    # Armature = inertia minus the standalone body's share (a tenth of the nominal 0.09).
    assert ranges["inertia"]["mujoco"]["low"] == pytest.approx(0.09 - z * 0.002 - 0.009)
    assert ranges["static"]["mujoco"] is None  # no MuJoCo attribute: said, not invented


def test_ranges_from_posterior_samples(files, capsys):
    rng = np.random.default_rng(1)
    cov = np.array([[4e-4, -1.5e-4], [-1.5e-4, 1e-4]])
    samples = rng.multivariate_normal([0.3, 0.25], cov, size=20000)
    noise = rng.uniform(size=(20000, 1))
    np.savez(files / "model.posterior.npz", samples=np.hstack([samples, noise]),
             names=np.array(["damping", "coulomb", "noise_std.position"]))  # fmt: skip
    document = dict(MODEL, mcmc={"samples_file": "model.posterior.npz"})
    (files / "model.json").write_text(json.dumps(document))
    code, _, err = _run(f"export {files}/model.json --ranges 0.5 -o {files}/r.json", capsys)
    assert code == 0, err
    result = json.loads((files / "r.json").read_text())
    damping = result["parameters"]["damping"]
    assert damping["source"].startswith("posterior samples")
    assert (damping["low"], damping["high"]) == tuple(np.quantile(samples[:, 0], (0.25, 0.75)))
    # The sample correlation, -0.75 in truth; its Monte Carlo error at n = 20000 is ~0.003.
    assert damping["correlation"]["coulomb"] == pytest.approx(-0.75, abs=0.015)
    assert "noise_std.position" not in result["parameters"]
    assert math.isclose(result["mass"], 0.5)


def test_help_explains_both_inputs(capsys):
    with pytest.raises(SystemExit):
        main(["export", "--help"])
    out = capsys.readouterr().out
    assert "REC.mcap" in out and "MODEL.json" in out and "--into ROBOT.xml --joint NAME" in out


def test_ranges_from_the_posterior_summary_without_samples(files, capsys):
    document = json.loads(json.dumps(MODEL))
    document["parameters"]["damping"]["posterior"] = {"mean": 0.31, "std": 0.02, "q05": 0.28,
                                                      "q50": 0.31, "q95": 0.35}  # fmt: skip
    (files / "model.json").write_text(json.dumps(document))
    code, _, err = _run(f"export {files}/model.json --ranges 0.9 -o {files}/r.json", capsys)
    damping = json.loads((files / "r.json").read_text())["parameters"]["damping"]
    assert code == 0 and (damping["low"], damping["high"]) == (0.28, 0.35)  # as MODEL.json says
    code, _, err = _run(f"export {files}/model.json --ranges 0.5 -o {files}/r5.json", capsys)
    damping = json.loads((files / "r5.json").read_text())["parameters"]["damping"]
    assert "damping: no posterior samples for a 0.5 range" in err  # an approximation: said
    assert damping["low"] == pytest.approx(0.31 - 0.6744897501960817 * 0.02, rel=1e-12)
    code, _, err = _run(f"export {files}/model.json --ranges 1.5 -o {files}/r6.json", capsys)
    assert code == 2 and "--ranges 1.5 must be a probability" in err

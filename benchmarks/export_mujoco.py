"""The exported MJCF stepped by MuJoCo vs the recording, beside diffsim's own replay.

    PYTHONPATH=$PWD python benchmarks/export_mujoco.py [--out DIR]

Fits the shipped recordings with the CLI (`diffsim identify`), exports each model with
`diffsim export MODEL.json -o JOINT.xml`, steps the MJCF with `mujoco.mj_step`
(benchmarks/_mujoco_replay.py: a numpy loop, the EMPS cascade controller closed around MuJoCo)
and prints the RMSE of each against the recording, with diffsim's replay of the same model.
Also: MuJoCo's default soft friction (solref_friction 0.02 s) beside the export's stiffened
one, and how far MuJoCo's frictionloss lets a joint creep under a load that exact Coulomb
friction holds.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import tempfile
from pathlib import Path

import jax
import mujoco
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _mujoco_replay as replay  # noqa: E402

import diffsim  # noqa: E402
from diffsim._cli import main  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _cli(command: str) -> None:
    if main(shlex.split(command)) != 0:
        raise SystemExit(f"failed: diffsim {command}")


def _default_friction(xml: str) -> str:
    spec = mujoco.MjSpec.from_string(xml)
    spec.joint("joint").solref_friction = [0.02, 1.0]  # MuJoCo's default
    return spec.to_xml()


def _row(name, mujoco_q, diffsim_q, measured, unit, extra=""):
    print(f"| {name} | {replay.rmse(mujoco_q, measured):.4g} | {replay.rmse(diffsim_q, measured):.4g} "
          f"| {replay.rmse(mujoco_q, diffsim_q):.3g} | {unit} | {extra} |")  # fmt: skip


def _diffsim(model, inputs):
    controller = model.controller or diffsim.controllers.Playback()
    return np.asarray(jax.jit(diffsim.simulate)(model.joint, controller, inputs).position)


def free_swing(out: Path) -> None:
    path = out / "swing.json"
    _cli(
        f"identify {ROOT}/recordings/free_swing.mcap --window 0.72: --friction coulomb -o {path} --force"
    )
    _cli(f"export {path} -o {out}/swing.xml --force")
    model = diffsim.load_model(path)
    measured = np.asarray(diffsim.read_recording(ROOT / "recordings/free_swing.mcap")
                          .trials[0]["position"])[720:]  # fmt: skip
    start = model.document["trials"][0]
    state = {k: start[k] for k in ("initial_position", "initial_velocity")}
    xml = (out / "swing.xml").read_text()
    diffsim_q = _diffsim(model, diffsim.trial_inputs(1e-3, length=len(measured), **state))
    zero = np.zeros(len(measured))
    _row("free swing, 4.28 s", replay.open_loop(xml, zero, **state), diffsim_q, measured, "rad")
    _row("free swing, MuJoCo's default friction solref", replay.open_loop(_default_friction(xml),
         zero, **state), diffsim_q, measured, "rad", "solref_friction 0.02 s")  # fmt: skip


def chirp(out: Path) -> None:
    sys.path.insert(0, str(ROOT / "tests"))
    from test_export_mujoco import CHIRP  # the geared joint with gravity of the test

    path = out / "chirp_model.json"
    path.write_text(json.dumps(CHIRP))
    rec = out / "chirp.mcap"
    _cli(f"simulate --model {path} --trial chirp --duration 3 --amplitude 0.4 --f0 0.2 --f1 8 "
         f"--noise 1e-4 --seed 3 -o {rec} --force")  # fmt: skip
    _cli(f"export {path} -o {out}/chirp.xml --force")
    trial = diffsim.read_recording(rec).trials[0]
    measured, torque = np.asarray(trial["position"]), np.asarray(trial["torque"])
    mujoco_q = replay.open_loop((out / "chirp.xml").read_text(), torque, initial_position=0.0,
                                initial_velocity=0.0)  # fmt: skip
    diffsim_q = _diffsim(
        diffsim.load_model(path), diffsim.trial_inputs(trial.sample_period, torque=torque)
    )
    _row("chirp (synthetic, noise 1e-4 rad), 3 s", mujoco_q, diffsim_q, measured, "rad")


def emps(out: Path) -> None:
    path = out / "emps.json"
    _cli(f"identify {ROOT}/recordings/emps.mcap --friction coulomb -o {path} --force")
    _cli(f"export {path} -o {out}/emps.xml --force")
    model = diffsim.load_model(path)
    trial = diffsim.read_recording(ROOT / "recordings/emps.mcap").trials[0]
    measured, reference = np.asarray(trial["position"]), np.asarray(trial["reference"])
    start = model.document["trials"][0]
    state = {k: start[k] for k in ("initial_position", "initial_velocity")}
    spec = model.document["controller"]
    gains = {k: spec[k] for k in ("kp", "kv", "drive_gain", "saturation")}
    xml = (out / "emps.xml").read_text()
    mujoco_q, _ = replay.cascade(
        xml, reference, sample_period=trial.sample_period, **gains, **state
    )
    diffsim_q = _diffsim(
        model, diffsim.trial_inputs(trial.sample_period, reference=reference, **state)
    )
    _row("EMPS closed loop (cascade around MuJoCo), 24.8 s", mujoco_q, diffsim_q, measured, "m")
    open_q = replay.open_loop(xml, np.asarray(trial["torque"]), **state)
    for n in (500, len(measured)):
        print(f"| EMPS open loop, recorded force, first {n / 1000:.3g} s | "
              f"{replay.rmse(open_q[:n], measured[:n]):.4g} | | | m | drifts: an integrating plant |")  # fmt: skip


def creep(out: Path) -> None:
    """A horizontal joint (0.05 kg m^2, Coulomb 0.3 N m) under a constant load below it:
    exact Coulomb friction holds it still; MuJoCo's soft frictionloss lets it creep."""
    document = {"version": 1, "joint": "rotary", "friction": "coulomb",
                "parameters": {"inertia": {"value": 0.05}, "coulomb": {"value": 0.3}}}  # fmt: skip
    path = out / "creep.json"
    path.write_text(json.dumps(document))
    _cli(f"export {path} -o {out}/creep.xml --force")
    xml = (out / "creep.xml").read_text()
    model = diffsim.load_model(path)
    print(
        "\n| load / Coulomb | frictionloss solref | MuJoCo: moved in 1 s [rad] | diffsim: moved [rad] |"
    )
    print("|---:|---|---:|---:|")
    for share in (0.5, 0.9):
        load = np.full(1000, share * 0.3)
        held = _diffsim(model, diffsim.trial_inputs(1e-3, torque=load))[-1]
        for name, text in (
            ("exported, 2 steps", xml),
            ("MuJoCo default, 0.02 s", _default_friction(xml)),
        ):
            moved = replay.open_loop(text, load, initial_position=0.0, initial_velocity=0.0)[-1]
            print(f"| {share:.0%} | {name} | {moved:.3g} | {held:.3g} |")


def run() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="keep the models and MJCFs here")
    args = parser.parse_args()
    jax.config.update("jax_enable_x64", True)
    out = args.out or Path(tempfile.mkdtemp(prefix="export_mujoco."))
    out.mkdir(parents=True, exist_ok=True)
    print(
        "| trial | MuJoCo vs recording | diffsim replay vs recording | MuJoCo vs diffsim | unit | note |"
    )
    print("|---|---:|---:|---:|---|---|")
    for case in (free_swing, chirp, emps, creep):
        case(out)


if __name__ == "__main__":
    run()

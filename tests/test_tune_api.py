"""One tuning entry: `tune.tune(leg_joints, WalkingTask(...))` returns the `TunedGains` of every
task, checkpoints and resumes as the other tasks do, and `gains_document` writes its GAINS.json
in the walking layout.

The walk itself (MuJoCo MJX, minutes to compile) is replaced in the fast tests by a smooth
function of the gains (`_bowl`): what they check is the loop around it (steps, refusals,
checkpoints, the result), which does not depend on what the walk is. The slow test walks.
"""

import json

import jax.numpy as jnp
import numpy as np
import pytest

import diffsim
import tune
import tune._walking_solve
from diffsim import leg
from diffsim._cli import main
from tests.conftest import write_knee_model
from tune._checkpoint import checkpoint_path
from tune._document import gains_from_document

B = 0.4169  # Elery's drive damping [N m s/rad]
# The walking GAINS.json's top-level keys, in order, as the walking writer has written them.
WALKING_LAYOUT = [
    "version", "controller", "task", "speed", "sample_rate", "gains", "baseline",
    "baseline_adaptation", "start", "timing", "constraints", "baseline_constraints",
    "performance", "baseline_performance", "start_performance", "optimiser",
]  # fmt: skip


def _bowl(gains, joints, reference, trial, settle=0):
    """RMS-like knee and ankle 'errors' [2] with their minimum inside the passive set."""
    kp = gains.stiffness / (2 * B / 1e-3)
    kd = gains.damping / B
    theta = gains.equilibrium
    terms = (kp - 0.3) ** 2 + (kd - 0.2) ** 2  # [state, joint]
    e = jnp.mean(terms, axis=0) + jnp.mean((theta - 0.1) ** 2, axis=0) + 1e-3
    return jnp.sqrt(e)


@pytest.fixture(scope="module")
def bowl():
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(tune._walking_solve, "walking_errors", _bowl)
        yield


TASK = tune.WalkingTask(speed=1.1, strides=0.5)
CONSTRAINTS = tune.Constraints(stability=tune.StabilityRequirement(human_stiffness=(100.0,)))


def _tune(task=TASK, progress=None, **solver):
    return tune.tune(
        leg.elery_joints(),
        task,
        constraints=CONSTRAINTS,
        solver=tune.Solver(**solver),
        progress=progress,
    )


@pytest.fixture(scope="module")
def whole(bowl):
    """Four iterations, uninterrupted, and what the progress callback heard."""
    seen = []
    return _tune(maxiter=4, progress=seen.append), seen


def test_walking_is_a_task_of_tune_with_its_result(whole):
    result, seen = whole
    assert isinstance(result, tune.TunedGains) and result.task == "walking"
    assert result.structure == "walking_fsm" and result.traces == {}
    assert [p.iteration for p in seen] == [1, 2, 3, 4] and all(p.maxiter == 4 for p in seen)
    # Inside the passive set a passive human spring leaves the loop stable: log |z|max < 0.
    assert all(p.violation < 0 for p in seen)
    history = result.optimiser["history"]
    assert [p.objective for p in seen] == history[1:]
    assert history == sorted(history, reverse=True)  # monotone: no step raises the loss
    assert result.status == "feasible" and result.binding is None
    # Four iterations stop at maxiter: the result says so beside "converged".
    assert result.optimiser["converged"] is False and result.optimiser["stop"] == "maxiter"
    assert any(w.startswith("not converged (maxiter) after 4 iterations") for w in result.warnings)
    # The gains are the walking controller's, flat and as `WalkingGains`.
    g = result.walking.gains
    assert result.gains["swing.knee.kp"] == float(g.stiffness[3, 0])
    assert result.gains["early_stance.ankle.theta_d"] == float(g.equilibrium[0, 1])
    assert result.baseline["swing.knee.kd"] == 23.0  # Table IV
    assert result.performance["objective"] < result.walking.start_performance["objective"]


def test_the_walking_task_refuses_what_it_cannot_use():
    joints = leg.elery_joints()
    with pytest.raises(diffsim.InputError, match="samples") as caught:
        tune.tune(joints, TASK, samples=np.ones((2, 1)), names=("damping",))
    assert caught.value.parameters == ("samples",)
    with pytest.raises(diffsim.InputError, match="structure"):
        tune.tune(joints, TASK, structure="admittance")
    bounds = tune.Constraints(bounds=(("kp", (0.0, 1.0)),))
    with pytest.raises(diffsim.InputError, match="bounds"):
        tune.tune(joints, TASK, constraints=bounds)
    # And the single-joint tasks refuse the human damping only walking uses.
    task = tune.Task(tune.default_reference(1000.0, duration=0.05), "track", substeps=1)
    with pytest.raises(diffsim.InputError, match="human_damping"):
        tune.tune(diffsim.Joint(), task, constraints=tune.Constraints(human_damping=1.0))


def test_gains_document_writes_the_walking_layout(whole):
    result, _ = whole
    doc = tune.gains_document(result, extra={"model": "KNEE.json"})
    assert list(doc) == [*WALKING_LAYOUT, "model"]
    assert doc["controller"] == "walking_fsm" and doc["speed"] == 1.1
    assert doc["gains"]["swing.knee.kp"] == {"value": result.gains["swing.knee.kp"], "unit": "N m/rad"}  # fmt: skip
    assert doc["start"]["mid_stance.knee.theta_d"]["unit"] == "rad"
    assert doc["timing"]["swing_time"]["unit"] == "s"
    assert doc["start_performance"] == result.walking.start_performance
    # The gains read back are the tuned ones.
    back = gains_from_document(json.loads(json.dumps(doc)))
    np.testing.assert_array_equal(back.stiffness, result.walking.gains.stiffness)
    np.testing.assert_array_equal(back.equilibrium, result.walking.gains.equilibrium)


class _Killed(Exception):
    pass


def test_a_walking_tuning_killed_and_resumed_by_the_cli_equals_an_uninterrupted_one(
    whole, tmp_path, capsys
):
    """Killed after iteration 2 (its checkpoint written), `diffsim tune --task walking
    --resume` takes it to 4: the gains and every objective of the uninterrupted run."""

    def kill_after_2(p):
        if p.iteration == 2:
            raise _Killed

    out = tmp_path / "GAINS.json"
    with pytest.raises(_Killed):
        _tune(maxiter=4, checkpoint=checkpoint_path(out), checkpoint_every=1, progress=kill_after_2)
    args = ["tune", str(write_knee_model(tmp_path)), "--task", "walking", "--strides", "0.5"]
    args += ["--human-stiffness", "100", "--maxiter", "4", "-o", str(out)]
    assert main([*args]) == 2  # a checkpoint there: --resume it, or --force anew
    assert not out.exists()
    assert main([*args, "--resume", "--checkpoint-every", "3"]) == 0
    printed = capsys.readouterr().out
    assert "resuming tuning at iteration 2" in printed and "checkpoint: iteration 3 of 4" in printed
    assert not checkpoint_path(out).exists()  # a finished run removes it
    doc, (result, _) = json.loads(out.read_text()), whole
    assert {n: g["value"] for n, g in doc["gains"].items()} == result.gains
    assert doc["optimiser"]["history"] == result.optimiser["history"]
    assert doc["optimiser"]["resumed_from_iteration"] == 2
    assert list(doc) == [*WALKING_LAYOUT, "model"]
    assert main([*args, "--resume", "-o", str(tmp_path / "Y.json")]) == 2  # no checkpoint


def test_a_walking_result_that_misses_a_constraint_exits_3_like_every_task(
    bowl, tmp_path, capsys, monkeypatch
):
    """One exit for every task: a constraint missed is exit 3, GAINS.json only with
    --allow-infeasible, and one line naming the constraint (walking wrote and exited 0)."""
    real = tune._walking_solve.walking_constraints

    def one_missed(gains, *args):
        out = real(gains, *args)
        name = sorted(out)[0]
        return {**out, name: {**out[name], "ok": False, "margin": -0.25}}

    monkeypatch.setattr(tune._walking_solve, "walking_constraints", one_missed)
    out = tmp_path / "GAINS.json"
    args = ["tune", str(write_knee_model(tmp_path)), "--task", "walking", "--strides", "0.5"]
    args += ["--human-stiffness", "100", "--maxiter", "1", "-o", str(out)]
    assert main(args) == 3 and not out.exists()
    captured = capsys.readouterr()
    assert "infeasible" in captured.err and "misses by 0.25" in captured.err, captured.err
    assert "nothing written" in captured.err and f"-> {out}" not in captured.out
    assert main([*args, "--allow-infeasible", "--force"]) == 3 and out.exists()
    doc = json.loads(out.read_text())
    assert any(not c["ok"] for c in doc["constraints"].values())


@pytest.mark.slow
def test_a_walked_tuning_stopped_and_resumed_equals_an_uninterrupted_one(tmp_path):
    """The same with the walk itself (MJX), over 0.3 stride and 2 iterations; a checkpoint
    of another problem (another speed: another start and gait) is refused."""
    task = tune.WalkingTask(speed=1.1, strides=0.3)
    whole = _tune(task, maxiter=2)
    path = tmp_path / "walk.npz"
    _tune(task, maxiter=1, checkpoint=path)
    resumed = _tune(task, maxiter=2, checkpoint=path, resume=True)
    assert resumed.optimiser["resumed_from_iteration"] == 1
    assert resumed.gains == whole.gains
    assert resumed.optimiser["history"] == whole.optimiser["history"]
    other = tune.WalkingTask(speed=1.2, strides=0.3)
    with pytest.raises(diffsim.InputError, match="another tuning problem"):
        _tune(other, maxiter=2, checkpoint=path, resume=True)

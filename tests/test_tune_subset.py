"""The robust optimiser on a subset of the posterior (`tune.Solver.samples`), verified over all.

The subset's choice is checked against its rules (the lowest-damping samples, deterministic),
its weighted mean objective against the mean over all samples within the Monte-Carlo error of
a draw of its size, and a tuning's shares against `verify` over every sample, including a
constraint that holds over the subset and fails at a sample outside it (infeasible).
"""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import diffsim
import tune
from tune._subset import optimise_subset
from tune._verify import batch_terms

RATE = 1000.0
NO_MARGINS = tune.StabilityRequirement(min_gain_margin_db=0.0, min_phase_margin_deg=0.0)


def _posterior(n, seed=0):
    rng = np.random.default_rng(seed)
    return np.stack([rng.normal(0.42, 0.03, n), rng.normal(0.07, 0.004, n)], axis=1)


def test_the_subset_holds_the_lowest_damping_samples_and_is_deterministic():
    samples = _posterior(500)
    b, inertia = samples[:, 0], samples[:, 1]
    subset = optimise_subset(b, inertia, 64, 0.99)
    assert len(subset.indices) == 64 and len(set(subset.indices.tolist())) == 64
    # Every sample the 1 % quantile over all 500 can land on (the 5 + 1 lowest b) is in it.
    assert set(np.argsort(b)[:6].tolist()) <= set(subset.indices.tolist())
    assert {int(np.argmin(inertia)), int(np.argmax(inertia))} <= set(subset.indices.tolist())
    # The weights count every sample once: the subset stands for all 500.
    assert subset.weights.sum() == 500 and np.all(subset.weights >= 1)
    again = optimise_subset(b.copy(), inertia.copy(), 64, 0.99)
    assert np.array_equal(again.indices, subset.indices)
    assert np.array_equal(again.weights, subset.weights)
    everything = optimise_subset(b, inertia, None, 0.99)
    assert np.array_equal(everything.indices, np.arange(500))
    assert np.array_equal(optimise_subset(b, inertia, 500, 0.99).indices, np.arange(500))
    with pytest.raises(ValueError, match="samples"):
        tune.Solver(samples=0)


def test_the_weighted_subset_mean_is_the_mean_over_all_within_monte_carlo_error():
    jax.config.update("jax_enable_x64", True)
    joint = diffsim.Joint(inertia=0.07, damping=0.42)
    samples, m = _posterior(240, seed=3), 24
    joints = tune.batch_joints(joint, samples, ("damping", "inertia"))
    task = tune.Task(tune.default_reference(RATE, duration=0.3), "track", substeps=2)
    gains = {"kp": jnp.asarray(300.0), "kd": jnp.asarray(0.05)}
    cost = np.asarray(batch_terms("pd", gains, joints, task)["cost"])
    subset = optimise_subset(samples[:, 0], samples[:, 1], m, 0.99)
    estimate = np.sum(subset.weights * cost[subset.indices]) / np.sum(subset.weights)
    # A random draw of m samples misses the mean by std / sqrt(m) (one standard error); four
    # of them is a bound a stratified choice, which only does better, must keep.
    tolerance = 4 * np.std(cost, ddof=1) / np.sqrt(m)
    print("mean", cost.mean(), "subset", estimate, "tolerance", tolerance)
    assert np.std(cost) > 0 and abs(estimate - cost.mean()) < tolerance


def test_shares_are_over_all_samples_and_a_miss_outside_the_subset_is_infeasible():
    jax.config.update("jax_enable_x64", True)
    joint = diffsim.Joint(inertia=0.07, damping=0.42)
    n, m = 40, 8
    samples = np.concatenate([_posterior(n, seed=5), np.zeros((n, 1))], axis=1)
    names = ("damping", "inertia", "offset")
    chosen = optimise_subset(samples[:, 0], samples[:, 1], m, 1.0).indices.tolist()
    # A sample the subset leaves out (its choice sees damping and inertia only), given a bias
    # torque no command within the limit holds.
    outlier = next(i for i in np.argsort(samples[:, 0])[n // 2 :].tolist() if i not in chosen)
    samples[outlier, 2] = 25.0
    task = tune.Task(
        tune.default_reference(RATE, duration=0.3), "track", torque_limit=20.0, substeps=2
    )
    constraints = tune.Constraints(margin=0.02, stability=NO_MARGINS, fraction=1.0)
    result = tune.tune(
        joint,
        task,
        samples=samples,
        names=names,
        constraints=constraints,
        solver=tune.Solver(maxiter=3, samples=m),
    )
    r = result.robust
    assert r["samples"] == n and r["optimised_over"]["samples"] == m
    assert r["optimised_over"]["of"] == n
    check = dict(margin=0.02, stability=NO_MARGINS, bounds=_bounds(result), fraction=1.0, mesh=None)
    joints = tune.batch_joints(joint, samples, names)
    direct = tune.verify(joint, joints, task, "pd", result.gains, **check)
    assert r["fractions"] == direct["robust"]["fractions"]
    assert result.performance["mean_objective"] == direct["performance"]["mean_objective"]
    # Over the subset every constraint holds; over all the outlier misses the torque limit.
    seen = jax.tree.map(lambda leaf: leaf[np.asarray(chosen)], joints)
    over_subset = tune.verify(joint, seen, task, "pd", result.gains, **check)["robust"]
    print("subset shares", over_subset["fractions"], "all", r["fractions"])
    assert over_subset["fraction_all"] == 1.0
    assert r["violations"]["torque_limit"] == [outlier]
    assert result.status == "infeasible"
    assert result.binding[0] == "torque_limit (share of samples)"
    assert result.binding[1] == pytest.approx(-1 / n)
    assert any("were not among those" in w for w in result.warnings)


def _bounds(result):
    """The gain boxes the tuning used, as its report states them."""
    return {
        n.removeprefix("bound_"): tuple(c["bounds"])
        for n, c in result.constraints.items()
        if n.startswith("bound_")
    }


def test_the_cli_flag_reaches_the_library(tmp_path, monkeypatch):
    from diffsim import Joint, model_document
    from diffsim._cli import main

    model = tmp_path / "m.json"
    model.write_text(json.dumps(model_document(Joint(inertia=0.07, damping=0.42))))
    posterior = tmp_path / "m.posterior.npz"
    np.savez(posterior, samples=_posterior(10), names=["damping", "inertia"])
    seen = []

    def fake(*args, solver, **kwargs):  # the options only: stop before any simulation
        seen.append(solver.samples)
        raise diffsim.InputError("stopped by the test", parameter="solver")

    monkeypatch.setattr(tune, "tune", fake)
    argv = ["tune", str(model), "--rate", "1000", "--task", "track", "--duration", "0.1",
            "--posterior", str(posterior), "-o", str(tmp_path / "g.json")]  # fmt: skip
    for extra in ([], ["--optimise-samples", "7"], ["--optimise-samples", "0"]):
        assert main([*argv, *extra]) == 2
    assert seen == [128, 7, None]
    assert main([*argv, "--optimise-samples", "-1"]) == 2
    assert not (tmp_path / "g.json").exists()

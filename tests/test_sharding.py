"""Sharded batches equal a single-device run (4 virtual CPU devices in a subprocess): the
batch of `simulate_batch`, the MCMC walkers, and the samples of posterior-robust tuning."""

import os
import socket
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent(
    """
    import jax, jax.numpy as jnp, numpy as np
    jax.config.update("jax_enable_x64", True)
    import diffsim as ds
    from diffsim._batch import simulate_batch, batch_mesh
    assert len(jax.devices()) == 4, jax.devices()
    rng = np.random.default_rng(0)
    joints = jax.vmap(lambda i, b, c, s: ds.Joint(inertia=i, damping=b, coulomb=c, static=s,
                                                  friction="stribeck"))(
        *(jnp.asarray(rng.uniform(lo, hi, 8)) for lo, hi in
          [(0.05, 0.1), (0.1, 0.5), (0.1, 0.2), (0.2, 0.3)]))
    pd = ds.controllers.PD(kp=20.0, kd=0.5)
    inputs = ds.position_chirp(duration=1.0, amplitude=0.3)
    sharded = simulate_batch(joints, pd, inputs)
    assert len(sharded.position.sharding.device_set) == 4
    single = simulate_batch(joints, pd, inputs, mesh=batch_mesh(jax.devices()[:1]))
    # Equal up to the last bits: XLA vectorises a slice of 2 and a batch of 8 differently.
    np.testing.assert_allclose(np.asarray(sharded.position), np.asarray(single.position),
                               rtol=1e-12, atol=1e-15)
    print("OK")
    """
)


# Walkers: 18 (9 a half-ensemble move, padded to 12 over 4 devices) on a simulated chirp's
# log-posterior; tuning: 10 samples (padded to 12, weighted zero). Values and gradients to
# 1e-12, the chain bit for bit.
MCMC_AND_TUNING = textwrap.dedent(
    """
    import jax, jax.numpy as jnp, numpy as np
    jax.config.update("jax_enable_x64", True)
    import diffsim as ds
    from diffsim._batch import batch_mesh, shard_batch
    assert len(jax.devices()) == 4, jax.devices()
    ONE = batch_mesh(jax.devices()[:1])

    # -- MCMC walkers: a simulated chirp's log-posterior, 18 walkers (9 a move: padded to 12)
    from identify import FitOptions, identify
    from identify.bayes import _mcmc
    from identify.bayes._options import SamplerOptions
    from identify.bayes._start import prepare
    model = ds.parse_model({"version": 1, "joint": "rotary", "friction": "viscous",
        "parameters": {"inertia": {"value": 0.05}, "damping": {"value": 0.2}},
        "sensor": {"resolution": 0.0, "noise_std": 1e-3}})
    options = {"duration": 1.0, "rate": 200.0, "amplitude": 0.5, "f0": 0.2, "f1": 10.0}
    rec = ds.synthetic_recording(model, ["chirp"], seed=1, options=options)
    fit = identify(
        rec.trials, friction="viscous", options=FitOptions(restarts=False, max_steps=20)
    ).chosen
    start = prepare(
        fit.problem, trial_names=("chirp",), std=fit.std, options=SamplerOptions(walkers=18)
    )
    batch = 9
    sharded = _mcmc.sharded_log_prob(start.posterior, batch)
    single = _mcmc.sharded_log_prob(start.posterior, batch, ONE)
    thetas = start.initial + 1e-3 * np.random.default_rng(1).standard_normal(start.initial.shape)
    np.testing.assert_allclose(sharded(thetas), single(thetas), rtol=1e-12, atol=0)
    # What _mcmc._Sharded hands the jitted log-posterior: its walkers stay spread.
    on_mesh = start.posterior.batched(shard_batch(jnp.asarray(thetas[:12]), batch_mesh()))
    assert len(on_mesh.sharding.device_set) == 4, on_mesh.sharding
    chains = [_mcmc.run_chain(f, start.initial, names=start.coordinates, steps=40, seed=2,
                              say=lambda m: None) for f in (sharded, single)]
    assert np.array_equal(chains[0].chain, chains[1].chain)
    np.testing.assert_allclose(chains[0].log_prob, chains[1].log_prob, rtol=1e-12)
    assert np.mean(chains[0].acceptance) > 0  # the chain moved

    # -- posterior-robust tuning: 10 samples (padded to 12)
    import tune
    from tune._optimise import _Options, _objective, _Problem, _spread, batch_joints
    joint = ds.Joint(inertia=0.07, damping=0.42)
    rng = np.random.default_rng(1)
    samples = np.stack([rng.normal(0.42, 0.03, 10), rng.normal(0.07, 0.003, 10)], axis=1)
    names = ("damping", "inertia")
    task = tune.Task(tune.default_reference(1000.0, duration=0.15), "track", substeps=2)
    joints = batch_joints(joint, samples, names)
    def problem(mesh):
        spread, weights = _spread(joints, True, mesh)
        return _Problem(spread, weights, task, jnp.array([800.0, 0.4]), jnp.array([0.4, 0.4]),
                        jnp.asarray(0.3), (jnp.zeros(2), jnp.ones(2)), jnp.asarray(0.0))
    opts = _Options("pd", (100.0, 1000.0, 10000.0), 1e3)
    x = jnp.array([0.4, 0.1])
    p4, p1 = problem(batch_mesh()), problem(ONE)
    assert len(jax.tree.leaves(p4.joints)[0].sharding.device_set) == 4
    assert jax.tree.leaves(p4.joints)[0].shape[0] == 12 and float(jnp.sum(p4.weights)) == 10
    # The problem is an argument, never a closed-over constant (as across hosts it must be).
    value_and_grad = jax.jit(lambda x, p: jax.value_and_grad(_objective(p, opts))(x))
    (v4, g4), (v1, g1) = value_and_grad(x, p4), value_and_grad(x, p1)
    np.testing.assert_allclose(float(v4), float(v1), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(g4), np.asarray(g1), rtol=1e-12)
    # The padded, weighted mean is the plain mean over the 10 samples.
    pd = tune.build_controller("pd", {"kp": x[0] * 800.0, "kd": x[1] * 0.4})
    plain = jnp.mean(jax.vmap(lambda j: tune.evaluate(j, pd, task)["objective"])(joints))
    assert float(v1) >= float(plain) - 1e-15  # the mean over 10 samples (+ a penalty >= 0)
    tuned = [tune.tune(joint, task, samples=samples, names=names, margin=0.02, maxiter=8, mesh=m)
             for m in (None, ONE)]
    for k in tuned[1].gains:
        np.testing.assert_allclose(tuned[0].gains[k], tuned[1].gains[k], rtol=1e-10)
    assert tuned[0].robust == tuned[1].robust
    assert tuned[0].optimiser["iterations"] == tuned[1].optimiser["iterations"]
    print("OK")
    """
)


def _run_on_4_devices(script: str) -> None:
    env = dict(
        os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu"
    )
    done = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip().endswith("OK")


def test_sharded_simulation_equals_single_device():
    _run_on_4_devices(SCRIPT)


def test_sharded_walkers_and_robust_tuning_equal_single_device():
    _run_on_4_devices(MCMC_AND_TUNING)


@pytest.mark.slow  # two processes fit and compile the same (minutes on a shared machine)
def test_two_hosts_shard_like_one_device():
    """The same script as two processes of 2 devices each under `jax.distributed` (gloo on
    localhost): the mesh spans both, results are gathered across them, and equal one device."""
    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    script = MCMC_AND_TUNING.replace(
        'jax.config.update("jax_enable_x64", True)\n',
        'jax.config.update("jax_enable_x64", True)\nimport sys\n'
        f'jax.distributed.initialize("localhost:{port}", num_processes=2, '
        "process_id=int(sys.argv[1]))\n",
        1,
    ).replace("batch_mesh(jax.devices()[:1])", "batch_mesh(jax.local_devices()[:1])")
    env = dict(
        os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu"
    )
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", script, str(i)],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    for proc in procs:
        out, err = proc.communicate(timeout=1800)
        assert proc.returncode == 0, err[-3000:]
        assert out.strip().endswith("OK")

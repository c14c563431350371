"""Sharded batches equal a single-device run (4 virtual CPU devices in a subprocess)."""

import os
import subprocess
import sys
import textwrap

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


def test_sharded_simulation_equals_single_device():
    env = dict(
        os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu"
    )
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip().endswith("OK")

"""GPU campaign: batched Stribeck-joint simulation under PD, joint-steps per second.

    python benchmarks/gpu.py [--batches 1000,10000,100000,1000000] [--duration 20]
        [--variant located,previous,plain]

`--variant` names the substeps to time, each in turn in one process (`gpu_variants.py`):
`located` the library's, `previous` its formulation of 1ecfa0e, `plain` the step without a
located reversal; the summary line gives each one's cost against `plain` where both ran.

A Stribeck joint (5 parameters drawn per batch member) under a PD controller tracks a 20 s,
1 kHz position chirp in float32; the running squared tracking error is summed inside the scan
(`diffsim.simulate_cost`), so memory stays flat. A joint-step is one plant substep of one
batch member. Beside it: plain MJX stepping an equivalent one-hinge model (armature, damping,
frictionloss, PD as a motor torque) for the same batch, over a shorter horizon scaled.

Roofline (per joint, per tick, float32): the loop body reads and writes the carry (position,
velocity, bristle, 2 PD states, cost: 6 floats = 48 B) and reads 5 batched parameters (20 B);
with `unroll` ticks fused per kernel the carry traffic is paid once per kernel. Arithmetic:
about 40 FLOP per substep (the Stribeck exp, the gravity sin, the proximal friction step).
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import diffsim as ds

sys.path.insert(0, str(Path(__file__).resolve().parent))
import gpu_variants  # noqa: E402

FLOP_PER_SUBSTEP = 40
BYTES_PER_TICK = 48 + 20


def batch_of_joints(size: int, dtype):
    rng = np.random.default_rng(0)
    draw = lambda lo, hi: jnp.asarray(rng.uniform(lo, hi, size), dtype=dtype)
    return jax.vmap(
        lambda i, b, c, s, v: ds.Joint(
            inertia=i,
            damping=b,
            coulomb=c,
            static=s,
            stribeck_velocity=v,
            friction="stribeck",
            terms=(),
        )
    )(draw(0.05, 0.1), draw(0.2, 0.6), draw(0.1, 0.3), draw(0.3, 0.5), draw(0.02, 0.1))


def diffsim_runner(size, duration, substeps, unroll, dtype):
    joints = batch_of_joints(size, dtype)
    inputs = ds.position_chirp(duration=duration, amplitude=0.3)
    inputs = jax.tree.map(lambda a: jnp.asarray(a, dtype) if hasattr(a, "dtype") else a, inputs)
    pd = ds.controllers.PD(kp=jnp.asarray(20.0, dtype), kd=jnp.asarray(0.5, dtype))
    pd = ds.controllers.PD(
        kp=pd.kp, kd=pd.kd, velocity=ds.controllers.BackwardDifference(jnp.asarray(jnp.inf, dtype))
    )
    cost = lambda tick: (tick.position - tick.reference) ** 2

    @jax.jit
    def run(joints):
        one = lambda j: ds.simulate_cost(j, pd, inputs, cost, substeps=substeps, unroll=unroll)
        return jax.vmap(one)(joints)

    return run, joints


def timed(fn, *args, repeats=3):
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    best = min(times)
    return best, first - best


def mjx_runner(size, steps):
    import mujoco
    from mujoco import mjx

    xml = """<mujoco><option timestep="0.001" integrator="Euler" gravity="0 0 0"/>
    <worldbody><body><joint name="j" type="hinge" axis="0 0 1" armature="0.07" damping="0.4"
    frictionloss="0.2"/><geom type="sphere" size="0.01" mass="1e-6" contype="0" conaffinity="0"/>
    </body></worldbody><actuator><motor joint="j"/></actuator></mujoco>"""
    model = mjx.put_model(mujoco.MjModel.from_xml_string(xml))
    data = jax.vmap(lambda _: mjx.make_data(model))(jnp.arange(size))
    reference = 0.3 * jnp.sin(jnp.linspace(0, 10, steps))

    @jax.jit
    def run(data):
        def step(d, r):
            ctrl = 20.0 * (r - d.qpos[:, 0]) - 0.5 * d.qvel[:, 0]
            d = d.replace(ctrl=ctrl[:, None])
            return jax.vmap(mjx.step, in_axes=(None, 0))(model, d), None

        return jax.lax.scan(step, data, reference)[0].qpos

    return run, data


def diffsim_rows(args, ticks, dtype) -> list[dict]:
    """Time each variant's substep over the batches x substeps x unroll grid, the variants
    side by side at each point of it (so a drift of the card's clock hits them alike)."""
    rows = []
    grid = [
        (size, substeps, unroll)
        for size in map(int, args.batches.split(","))
        for substeps in map(int, args.substeps.split(","))
        for unroll in map(int, args.unroll.split(","))
    ]
    for (size, substeps, unroll), variant in itertools.product(grid, args.variant.split(",")):
        gpu_variants.use(variant)
        run, joints = diffsim_runner(size, args.duration, substeps, unroll, dtype)
        best, compile_s = timed(run, joints)
        steps = size * ticks * substeps
        rows.append(
            dict(
                engine="diffsim",
                variant=variant,
                batch=size,
                substeps=substeps,
                unroll=unroll,
                seconds=best,
                compile=compile_s,
                steps_per_s=steps / best,
                bytes=size * ticks * BYTES_PER_TICK / unroll,
                flop=steps * FLOP_PER_SUBSTEP,
            )
        )
        print(
            f"diffsim {variant:>8} batch {size:>8} substeps {substeps:>2} unroll {unroll:>2}: "
            f"{best:8.3f} s  {steps / best:.3e} joint-steps/s  (compile {compile_s:.1f} s)",
            flush=True,
        )
    return rows


def print_costs(rows: list[dict]) -> None:
    """Each variant's time against `plain` at the same batch, substeps and unroll."""
    key = lambda r: (r["batch"], r["substeps"], r["unroll"])
    plain = {key(r): r["seconds"] for r in rows if r["variant"] == "plain"}
    for r in rows:
        if r["variant"] != "plain" and key(r) in plain:
            print(
                f"cost of {r['variant']} against plain at batch {r['batch']} substeps "
                f"{r['substeps']} unroll {r['unroll']}: {r['seconds'] / plain[key(r)]:.2f}x"
            )


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--batches", default="1000,10000,100000,1000000")
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--substeps", default="1,10")
    p.add_argument("--unroll", default="1,8,32")
    p.add_argument("--mjx-steps", type=int, default=200)
    p.add_argument("--mjx-batches", default="1000,100000")
    p.add_argument(
        "--variant", default="located", help="comma list of: " + ", ".join(gpu_variants.VARIANTS)
    )
    p.add_argument("--json", default=None)
    args = p.parse_args()
    dtype = jnp.float32
    device = jax.devices()[0]
    print(f"device: {device.device_kind} ({device.platform}), jax {jax.__version__}")
    ticks = int(args.duration * 1000)
    rows = []
    rows = diffsim_rows(args, ticks, dtype)
    print_costs(rows)
    for size in (int(b) for b in args.mjx_batches.split(",") if b):  # "" skips MJX
        run, data = mjx_runner(size, args.mjx_steps)
        best, compile_s = timed(run, data)
        rate = size * args.mjx_steps / best
        rows.append(
            dict(
                engine="mjx",
                batch=size,
                substeps=1,
                unroll=1,
                seconds=best,
                compile=compile_s,
                steps_per_s=rate,
            )
        )
        print(
            f"mjx     batch {size:>8} ({args.mjx_steps} steps): {best:8.3f} s  {rate:.3e} steps/s",
            flush=True,
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"device": device.device_kind, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()

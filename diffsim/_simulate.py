"""simulate(joint, controller, inputs) -> Trajectory: a `lax.scan` over controller ticks.

Each tick: the sensor reads the position, the controller computes a command, the drive
delays and saturates it, and the plant integrates `substeps` substeps under that command held
constant (zero-order hold). Everything is a pure function of pytrees, so

    jax.vmap(simulate, in_axes=(0, None, None))(joints, controller, inputs)

batches over parameter sets (or gains, or trials), `jit` compiles once per shape, and
reverse-mode gradients flow through whole trials; each tick is rematerialised
(`jax.checkpoint`), so memory grows with ticks, not substeps.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PRNGKeyArray

from ._integrator import JointState, substep
from ._joint import Joint
from ._sensor import Sensor
from .controllers import AbstractController, Sample


class TrialInputs(eqx.Module):
    """What a trial feeds the loop, one value per controller tick (SI units, joint side).

    Attributes:
        sample_period: controller tick T [s] (static: it fixes the discretisation).
        reference: desired position [rad or m], shape [time].
        reference_velocity: desired velocity [rad/s or m/s], shape [time].
        torque: open-loop / feed-forward / desired torque [N m or N], shape [time].
        external: external torque on the joint (human, load) [N m or N], shape [time].
        initial_position: [rad or m].
        initial_velocity: [rad/s or m/s].
    """

    reference: Float[Array, " time"]
    reference_velocity: Float[Array, " time"]
    torque: Float[Array, " time"]
    external: Float[Array, " time"]
    initial_position: Float[Array, ""]
    initial_velocity: Float[Array, ""]
    sample_period: float = eqx.field(static=True)

    @property
    def time(self) -> Float[Array, " time"]:
        n = self.reference.shape[-1]
        return jnp.arange(n, dtype=self.reference.dtype) * self.sample_period


def trial_inputs(
    sample_period: float,
    *,
    reference=None,
    reference_velocity=None,
    torque=None,
    external=None,
    initial_position=0.0,
    initial_velocity=0.0,
    length: int | None = None,
) -> TrialInputs:
    """Build `TrialInputs`, zero-filling what is not given; the reference velocity defaults to
    the reference's central difference."""
    given = [a for a in (reference, reference_velocity, torque, external) if a is not None]
    n = length if length is not None else jnp.shape(given[0])[-1]
    zeros = jnp.zeros(n)
    reference = zeros if reference is None else jnp.asarray(reference)
    if reference_velocity is None:
        reference_velocity = jnp.gradient(reference, sample_period) if n > 1 else zeros
    return TrialInputs(
        reference=reference,
        reference_velocity=jnp.asarray(reference_velocity),
        torque=zeros if torque is None else jnp.asarray(torque),
        external=zeros if external is None else jnp.asarray(external),
        initial_position=jnp.asarray(initial_position),
        initial_velocity=jnp.asarray(initial_velocity),
        sample_period=float(sample_period),
    )


class Trajectory(eqx.Module):
    """What happened, sampled at the start of each tick, shape [time] each.

    position, velocity: the true state [rad, rad/s or m, m/s].
    measured_position: what the sensor read (the controller's input) [rad or m].
    command: the actuator torque applied over the tick, after delay and saturation [N m or N].
    """

    time: Float[Array, " time"]
    position: Float[Array, " time"]
    velocity: Float[Array, " time"]
    measured_position: Float[Array, " time"]
    command: Float[Array, " time"]


def simulate(
    joint: Joint,
    controller: AbstractController,
    inputs: TrialInputs,
    *,
    substeps: int = 10,
    sensor: Sensor | None = None,
    key: PRNGKeyArray | None = None,
    unroll: int = 1,
) -> Trajectory:
    """Simulate a joint under a sampled controller.

    Args:
        joint: plant parameters.
        controller: the discrete law (its gains are differentiable leaves).
        inputs: per-tick reference, torques and the initial state.
        substeps: plant substeps per tick; the step is T / substeps. First-order accurate in
            it (see `diffsim._integrator`).
        sensor: quantisation and noise of the position the controller and the log see; none
            by default (exact readings).
        key: PRNG key for the sensor noise; without one the sensor adds no noise.
        unroll: ticks per loop iteration (`lax.scan`'s unroll): on a GPU, several ticks fuse
            into one kernel and the state stays on chip between them (their substeps
            unrolled too); on the CPU the substeps stay a loop, and 4 ticks an iteration
            make batches of 2 to 8 joints 1.4-1.55x faster (fewer loop dispatches) but a
            single joint 3.6x slower (`loop_unroll`).

    Returns:
        The trajectory at the controller ticks.
    """
    emit = lambda tick: (tick.position, tick.velocity, tick.measured_position, tick.command)
    _, outputs = _rollout(joint, controller, inputs, substeps, sensor, key, emit, None, unroll)
    return Trajectory(inputs.time, *outputs)


def loop_unroll(batch: int) -> int:
    """The `unroll` of `simulate` for `batch` joints simulated together on the default backend.

    Measured on a 2-core x86 CPU (`benchmarks/loop_shapes.py`: a closed-loop Coulomb joint, 10
    substeps, 24 841 ticks): 4 ticks an iteration made batches of 2 and 8 joints 1.55x and 1.41x
    faster, 64 and 128 1.09x and 1.04x, but a single joint 3.6x slower and 512 joints 5 %
    slower: between, the loop's per-iteration dispatch dominates. Elsewhere 1, the plain loop
    (GPU callers choose their own: a block of ticks there is one fused kernel).
    """
    if jax.default_backend() != "cpu":
        return 1
    return 4 if 2 <= batch <= 64 else 1


def simulate_cost(
    joint: Joint,
    controller: AbstractController,
    inputs: TrialInputs,
    cost: Callable[[Tick], Float[Array, ""]],
    *,
    substeps: int = 10,
    sensor: Sensor | None = None,
    key: PRNGKeyArray | None = None,
    unroll: int = 1,
) -> Float[Array, ""]:
    """The sum over ticks of `cost(tick)`, accumulated inside the scan.

    Nothing per tick is stored, so memory stays flat in the trial's length: this is the form
    for large batches (a million joints over 20 s) and for tuning objectives. Arguments as
    `simulate`.
    """
    total, _ = _rollout(joint, controller, inputs, substeps, sensor, key, None, cost, unroll)
    return total


class Tick(NamedTuple):
    """One controller tick as a running cost sees it (all scalars)."""

    position: Float[Array, ""]
    velocity: Float[Array, ""]
    measured_position: Float[Array, ""]
    command: Float[Array, ""]
    reference: Float[Array, ""]
    reference_velocity: Float[Array, ""]
    torque: Float[Array, ""]
    external: Float[Array, ""]


def _rollout(joint, controller, inputs, substeps, sensor, key, emit, cost, unroll):
    """The scan shared by `simulate` (emit per-tick outputs) and `simulate_cost` (sum)."""
    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps}")
    period = inputs.sample_period
    dt = period / substeps
    n = inputs.reference.shape[-1]
    sensor = Sensor() if sensor is None else sensor
    keys = None if key is None else jax.random.split(key, n)

    def sample_at(k_inputs, position, k_key):
        reference, reference_velocity, torque, external = k_inputs
        measured = sensor.measure(position, k_key)
        return Sample(measured, reference, reference_velocity, torque, external)

    per_tick = (inputs.reference, inputs.reference_velocity, inputs.torque, inputs.external)
    plant = JointState(
        inputs.initial_position,
        inputs.initial_velocity,
        jnp.zeros_like(inputs.initial_position),
    )
    first = jax.tree.map(lambda a: a[0], per_tick)
    first_key = None if keys is None else keys[0]
    controller_state = controller.init(sample_at(first, plant.position, first_key))
    delay_line = jnp.zeros((joint.drive.delay,), dtype=inputs.torque.dtype)
    total = jnp.zeros((), dtype=inputs.torque.dtype)

    @jax.checkpoint
    def tick(carry, xs):
        plant, controller_state, delay_line, total = carry
        k_inputs, k_key = xs
        sample = sample_at(k_inputs, plant.position, k_key)
        controller_state, command = controller.step(controller_state, sample, period)
        if joint.drive.delay:
            delay_line, command = _delay(delay_line, command)
        command = joint.saturate(command)
        applied = command + sample.external

        # A loop on the CPU: XLA's CPU fusion duplicates the shared subexpressions of
        # unrolled substeps (a tick took 1.3x longer at batch 8). Unrolled on a GPU when the
        # ticks are, so a block of ticks is one fused kernel.
        def body(state, _):
            return substep(joint, state, applied, dt), None

        inner = substeps if unroll > 1 and jax.default_backend() != "cpu" else 1
        next_plant, _ = jax.lax.scan(body, plant, None, length=substeps, unroll=inner)
        now = Tick(plant.position, plant.velocity, sample.position, command, *k_inputs)
        if cost is not None:
            total = total + cost(now)
        out = None if emit is None else emit(now)
        return (next_plant, controller_state, delay_line, total), out

    carry = (plant, controller_state, delay_line, total)
    (_, _, _, total), outputs = jax.lax.scan(tick, carry, (per_tick, keys), unroll=unroll)
    return total, outputs


def _delay(line: Float[Array, " delay"], command):
    """Push `command` into a FIFO of controller samples; pop the oldest."""
    return jnp.concatenate([line[1:], command[None]]), line[0]

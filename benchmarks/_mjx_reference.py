"""The benchmark's closed loop on MuJoCo MJX: a one-joint MJCF model stepped by `mjx.step`.

The joint is a hinge whose `armature` is the joint inertia (the link itself is given a
negligible 1e-12 kg m^2), with `damping` for viscous friction and `frictionloss` for Coulomb
friction, gravity off and MuJoCo's Euler integrator (semi-implicit, implicit in the damping,
like diffsim's). MJX has no Stribeck curve, so the breakaway `static` and `stribeck_velocity`
have no counterpart: frictionloss is `coulomb`, a soft constraint solved by MJX's Newton solver
each step (MuJoCo's default solver settings). The PD law and the zero-order hold are the ones of
`_numpy_reference`: the command is computed once per tick from `qpos` and applied through
`qfrc_applied` for `substeps` calls of `mjx.step` with timestep T / substeps.

A batch of parameter sets is `jax.vmap` over `simulate`: each element writes its parameters
into the model's `dof_armature`, `dof_damping`, `dof_frictionloss` (and `dof_invweight0`, which
MuJoCo derives from the inertia and the constraint solver scales by).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx

PARAMETERS = ("inertia", "damping", "coulomb")

MJCF = """
<mujoco model="friction_joint">
  <option timestep="{timestep}" integrator="Euler" gravity="0 0 0"/>
  <worldbody>
    <body name="link">
      <joint name="joint" type="hinge" axis="0 0 1" armature="{inertia}" damping="{damping}"
             frictionloss="{coulomb}"/>
      <inertial pos="0 0 0" mass="1e-6" diaginertia="1e-12 1e-12 1e-12"/>
    </body>
  </worldbody>
</mujoco>
"""


def model(inertia: float, damping: float, coulomb: float, timestep: float) -> mjx.Model:
    """The MJX model of one joint [kg m^2, N m s/rad, N m, s], in JAX's default float type."""
    xml = MJCF.format(inertia=inertia, damping=damping, coulomb=coulomb, timestep=timestep)
    return mjx.put_model(mujoco.MjModel.from_xml_string(xml))


def simulate(
    mjx_model: mjx.Model,
    params: dict,
    kp: float,
    kd: float,
    torque: jax.Array,
    *,
    sample_period: float,
    substeps: int = 1,
    initial_position: float = 0.0,
) -> dict[str, jax.Array]:
    """One parameter set's trial; `mjx_model.opt.timestep` must be sample_period / substeps.

    Args:
        mjx_model: from `model`; its joint parameters are replaced by `params`.
        params: scalar `inertia`, `damping`, `coulomb` [kg m^2, N m s/rad, N m].
        kp, kd: PD gains [N m/rad, N m s/rad], about a zero reference.
        torque: feed-forward torque per tick [N m], shape [time].

    Returns:
        {"position", "velocity", "command"} at the start of each tick, shape [time].
    """
    one = lambda name: jnp.reshape(params[name], (1,)).astype(mjx_model.dof_armature.dtype)
    m = mjx_model.tree_replace(
        {
            "dof_armature": one("inertia"),
            "dof_damping": one("damping"),
            "dof_frictionloss": one("coulomb"),
            "dof_invweight0": 1 / one("inertia"),
        }
    )
    data = mjx.make_data(m)
    data = data.replace(qpos=data.qpos.at[0].set(initial_position))

    def tick(carry, u_ff):
        data, previous = carry
        q, v = data.qpos[0], data.qvel[0]
        velocity = (q - previous) / sample_period
        command = kp * (0 - q) + kd * (0 - velocity) + u_ff
        data = data.replace(qfrc_applied=jnp.reshape(command, (1,)))
        data, _ = jax.lax.scan(lambda d, _: (mjx.step(m, d), None), data, None, length=substeps)
        return (data, q), (q, v, command)

    start = (data, data.qpos[0])
    _, (position, velocity, command) = jax.lax.scan(tick, start, torque.astype(data.qpos.dtype))
    return {"position": position, "velocity": velocity, "command": command}

"""What tuning minimises, all through `diffsim.simulate`: gains -> controller -> trajectory -> cost.

Two tasks:

- `track`: follow a position reference; the cost is the tracking RMSE [rad or m].
- `impedance`: render a target stiffness k* and damping c* to an external torque; a torque
  chirp is applied with the reference held at zero, and a least-squares fit of
  tau_ext = J_r ddq + c_r dq + k_r q to the simulated motion gives the rendered stiffness
  k_r and damping c_r; the cost is the squared relative error ((k_r - k*)/k*)^2 +
  ((c_r - c*)/c*)^2 (smooth at its zero, where the root is not: the optimiser can reach a
  stationary point), reported beside its root `impedance_error`.

The objective is the cost and nothing else: torque and velocity limits are constraints of the
optimisation (`tune._problem`), their peaks are reported here.
"""

from __future__ import annotations

import math
from typing import Literal

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

import diffsim
from diffsim import controllers as C

Scalar = Float[Array, ""]
TASKS = ("track", "impedance")

# Controller structure -> the gains it has, in the order of the optimiser's vector.
STRUCTURES: dict[str, tuple[str, ...]] = {
    "pd": ("kp", "kd"),
    "friction_feedforward": ("kp", "kd", "kf"),
    "admittance": ("admittance_stiffness", "admittance_damping", "kp", "kd"),
}


def gain_unit(name: str, kind: str = "rotary") -> str:
    """SI unit of a gain for a rotary or prismatic joint."""
    angle, torque = ("rad", "N m") if kind == "rotary" else ("m", "N")
    return {
        "kp": f"{torque}/{angle}",
        "kd": f"{torque} s/{angle}",
        "kf": torque,
        "admittance_stiffness": f"{torque}/{angle}",
        "admittance_damping": f"{torque} s/{angle}",
    }[name]


def build_controller(structure: str, gains: dict[str, Scalar]) -> C.AbstractController:
    """The controller of a structure from name -> gain (array leaves, differentiable)."""
    pd = C.PD(gains["kp"], gains["kd"])
    if structure == "pd":
        return pd
    if structure == "friction_feedforward":
        return C.FrictionFeedforward(gains["kf"], inner=pd)
    if structure == "admittance":
        return C.Admittance(gains["admittance_stiffness"], gains["admittance_damping"], inner=pd)
    raise ValueError(f"structure must be one of {tuple(STRUCTURES)}, got {structure!r}")


def controller_gains(controller: C.AbstractController) -> tuple[str, dict[str, float]]:
    """(structure, name -> value) of a PD, PD + friction feed-forward or admittance over PD;
    `ValueError` for any other controller."""
    if isinstance(controller, C.PD):
        return "pd", {"kp": float(controller.kp), "kd": float(controller.kd)}
    if isinstance(controller, C.FrictionFeedforward) and isinstance(controller.inner, C.PD):
        _, inner = controller_gains(controller.inner)
        return "friction_feedforward", {**inner, "kf": float(controller.kf)}
    if isinstance(controller, C.Admittance) and isinstance(controller.inner, C.PD):
        _, inner = controller_gains(controller.inner)
        return "admittance", {
            "admittance_stiffness": float(controller.stiffness),
            "admittance_damping": float(controller.damping),
            **inner,
        }
    raise ValueError(f"cannot tune a {type(controller).__name__} controller")


class Task(eqx.Module):
    """A tuning task: the trial it runs and what it asks for.

    Attributes:
        inputs: the trial (reference for `track`, external torque for `impedance`).
        kind: "track" or "impedance" (static).
        target_stiffness: k* [N m/rad] (impedance).
        target_damping: c* [N m s/rad] (impedance).
        torque_limit: largest allowed |command| [N m]; inf for none.
        velocity_limit: largest allowed |velocity| [rad/s]; inf for none.
        substeps: plant substeps per controller tick (static).
    """

    inputs: diffsim.TrialInputs
    kind: Literal["track", "impedance"] = eqx.field(static=True)
    target_stiffness: float = eqx.field(static=True, default=0.0)
    target_damping: float = eqx.field(static=True, default=0.0)
    torque_limit: float = eqx.field(static=True, default=math.inf)
    velocity_limit: float = eqx.field(static=True, default=math.inf)
    substeps: int = eqx.field(static=True, default=5)

    def __check_init__(self):
        if self.kind not in TASKS:
            raise ValueError(f"task must be one of {TASKS}, got {self.kind!r}")


def default_reference(rate: float, *, duration: float = 2.0, amplitude: float = 0.3):
    """A position chirp 0.2 -> 2 Hz of `amplitude` [rad]: gait-like frequencies."""
    return diffsim.position_chirp(duration=duration, rate=rate, f0=0.2, f1=2.0, amplitude=amplitude)


def impedance_chirp(rate: float, amplitude: float, *, duration: float = 2.0):
    """External torque chirp 0.2 -> 3 Hz of `amplitude` [N m], reference held at zero."""
    t = np.arange(int(round(duration * rate))) / rate
    from diffsim._trials import chirp_signal

    return diffsim.trial_inputs(1 / rate, external=amplitude * chirp_signal(t, 0.2, 3.0, duration))


def rendered_impedance(
    trajectory: diffsim.Trajectory, external: Float[Array, " time"], sample_period: float
) -> tuple[Scalar, Scalar, Scalar]:
    """(stiffness, damping, inertia) of the least-squares fit tau_ext = J ddq + c dq + k q.

    Columns are scaled to unit RMS before the normal equations so the 3x3 solve stays well
    conditioned whatever the units; the fit is differentiable in the trajectory.
    """
    q, v = trajectory.position, trajectory.velocity
    a = jnp.gradient(v, sample_period)
    x = jnp.stack([q, v, a], axis=1)
    scale = jnp.sqrt(jnp.mean(x**2, axis=0)) + 1e-30
    xs = x / scale
    coef = jnp.linalg.solve(xs.T @ xs, xs.T @ external) / scale
    return coef[0], coef[1], coef[2]


def evaluate(
    joint: diffsim.Joint, controller: C.AbstractController, task: Task
) -> dict[str, Scalar]:
    """Simulate the task once and return every term: `objective` (= `cost`, what the tuner
    minimises), the task's metrics, and peak torque and velocity."""
    trajectory = diffsim.simulate(joint, controller, task.inputs, substeps=task.substeps)
    out = {
        "peak_torque": jnp.max(jnp.abs(trajectory.command)),
        "peak_velocity": jnp.max(jnp.abs(trajectory.velocity)),
    }
    if task.kind == "track":
        error = trajectory.position - task.inputs.reference
        rmse = jnp.sqrt(jnp.mean(error**2))
        out.update(rmse=rmse, max_error=jnp.max(jnp.abs(error)), cost=rmse)
    else:
        external = task.inputs.external
        k, c, inertia = rendered_impedance(trajectory, external, task.inputs.sample_period)
        cost = ((k - task.target_stiffness) / task.target_stiffness) ** 2 + (
            (c - task.target_damping) / task.target_damping
        ) ** 2
        # What the human would feel beyond the target impedance (the link inertia stays).
        acceleration = jnp.gradient(trajectory.velocity, task.inputs.sample_period)
        ideal = (
            task.target_stiffness * trajectory.position
            + task.target_damping * trajectory.velocity
            + joint.total_inertia * acceleration
        )
        out.update(
            rendered_stiffness=k,
            rendered_damping=c,
            rendered_inertia=inertia,
            impedance_error=jnp.sqrt(cost),
            rmse=jnp.sqrt(jnp.mean((external - ideal) ** 2)),
            cost=cost,
        )
    out["objective"] = out["cost"]
    return out


OBJECTIVE_NAMES = {
    "track": "tracking RMSE [rad or m]",
    "impedance": "squared relative impedance error ((k-k*)/k*)^2 + ((c-c*)/c*)^2",
}


def trajectory(joint: diffsim.Joint, controller: C.AbstractController, task: Task):
    """The simulated trajectory of a task (for the report's before/after data)."""
    return diffsim.simulate(joint, controller, task.inputs, substeps=task.substeps)

"""The finite-state impedance walking controller of Elery, Rezazadeh, Nesler and Gregg.

Five states, entered in this order every stride:

| state | law | leaves when |
|---|---|---|
| early stance | impedance about theta_d (Table IV) | ankle dorsiflexion >= q_a,ms |
| mid-stance | impedance, stiff ankle | ankle dorsiflexion >= q_a,po (Table V); t := 0 |
| push-off | PD on time-based theta_d(t) | t >= t_po |
| swing | PD on time-based theta_d(t) | t >= t_sw |
| touchdown | gains and theta_d blended to early stance's | t >= t_td |

Torque at each joint: tau = K_p (theta_d - theta) + K_d (dtheta_d - dtheta); dtheta_d = 0 in
the impedance states, so there it is the paper's tau = K_p (theta_d - theta) - K_d dtheta.
Every change of K_p, K_d, theta_d is a cubic spline (`diffsim.leg._splines`) from the value
in use at the switch: over `transition_time`, and over the whole touchdown state (t_sw to
t_td), so contact is expected rather than sensed.

The time-based trajectories come from the reference stride: push-off starts at the reference
phase phi_po where its ankle first reaches q_a,po, and theta_d(t) runs through the rest of
the reference stride in t_td, so it ends at the reference's heel strike.

Sign conventions (diffsim.leg): knee flexion and ankle dorsiflexion positive [rad].
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from .._errors import InputError
from ._splines import blend, smoothstep, smoothstep_slope

EARLY_STANCE, MID_STANCE, PUSH_OFF, SWING, TOUCHDOWN = range(5)
STATES = ("early_stance", "mid_stance", "push_off", "swing", "touchdown")
KNEE, ANKLE = 0, 1

Scalar = Float[Array, ""]

# Table IV, rows early stance, mid-stance, push-off, swing; columns knee, ankle. The push-off
# ankle stiffness is speed dependent (Table V) and filled in by `table_gains`.
TABLE_IV_STIFFNESS = np.array([[284.0, 246.0], [284.0, 992.0], [458.0, np.nan], [573.0, 688.0]])
TABLE_IV_DAMPING = np.array([[11.0, 11.0], [11.0, 17.0], [11.0, 17.0], [23.0, 17.0]])
TABLE_IV_EQUILIBRIUM = np.array([[0.09, 0.0], [0.09, 0.07]])  # early, mid-stance [rad]
TABLE_IV_MID_STANCE_ANGLE = 0.07  # q_a,ms [rad]

# Table V: speed [m/s] -> ankle push-off K_p [N m/rad], q_a,po [rad], t_po, t_sw, t_td [s].
TABLE_V = {
    "able-bodied": np.array(
        [
            [0.9, 344.0, 0.14, 0.55, 0.86, 0.95],
            [1.1, 401.0, 0.13, 0.47, 0.74, 0.82],
            [1.3, 458.0, 0.12, 0.40, 0.63, 0.70],
            [1.6, 458.0, 0.11, 0.30, 0.54, 0.60],
        ]
    ),
    "amputee": np.array(
        [
            [0.9, 286.0, 0.10, 0.35, 0.58, 0.65],
            [1.1, 401.0, 0.10, 0.35, 0.54, 0.60],
            [1.3, 458.0, 0.10, 0.35, 0.54, 0.60],
            [1.6, 458.0, 0.09, 0.25, 0.44, 0.50],
        ]
    ),
}


class WalkingGains(eqx.Module):
    """The controller's parameters, all array leaves (tuning differentiates through them).

    Attributes:
        stiffness: K_p [N m/rad], shape [4, 2]: rows early stance, mid-stance, push-off,
            swing (touchdown blends to early stance's); columns knee, ankle.
        damping: K_d [N m s/rad], shape [4, 2], same layout.
        equilibrium: theta_d of early and mid-stance [rad], shape [2, 2].
        mid_stance_angle: q_a,ms, ankle dorsiflexion that ends early stance [rad].
        push_off_angle: q_a,po, ankle dorsiflexion that starts push-off [rad].
        push_off_time, swing_time, touchdown_time: t_po, t_sw, t_td, measured from the start
            of push-off [s].
        transition_time: spline duration at the other state changes [s].
    """

    stiffness: Float[Array, "4 2"] = eqx.field(converter=jnp.asarray)
    damping: Float[Array, "4 2"] = eqx.field(converter=jnp.asarray)
    equilibrium: Float[Array, "2 2"] = eqx.field(converter=jnp.asarray)
    mid_stance_angle: Scalar = eqx.field(converter=jnp.asarray)
    push_off_angle: Scalar = eqx.field(converter=jnp.asarray)
    push_off_time: Scalar = eqx.field(converter=jnp.asarray)
    swing_time: Scalar = eqx.field(converter=jnp.asarray)
    touchdown_time: Scalar = eqx.field(converter=jnp.asarray)
    transition_time: Scalar = eqx.field(default=0.05, converter=jnp.asarray)


def table_gains(speed: float, subject: str = "able-bodied", **overrides) -> WalkingGains:
    """Table IV plus Table V at a walking `speed` [m/s], linearly interpolated between its rows
    (0.9 to 1.6 m/s); `subject` is "able-bodied" or "amputee"."""
    if subject not in TABLE_V:
        raise InputError(f"subject must be one of {tuple(TABLE_V)}, got {subject!r}")
    table = TABLE_V[subject]
    if not table[0, 0] <= speed <= table[-1, 0]:
        raise InputError(
            f"speed {speed} m/s is outside Table V's {table[0, 0]} to {table[-1, 0]} m/s"
        )
    row = [np.interp(speed, table[:, 0], table[:, j]) for j in range(1, 6)]
    stiffness = TABLE_IV_STIFFNESS.copy()
    stiffness[PUSH_OFF, ANKLE] = row[0]
    values = dict(
        stiffness=stiffness,
        damping=TABLE_IV_DAMPING,
        equilibrium=TABLE_IV_EQUILIBRIUM,
        mid_stance_angle=TABLE_IV_MID_STANCE_ANGLE,
        push_off_angle=row[1],
        push_off_time=row[2],
        swing_time=row[3],
        touchdown_time=row[4],
    )
    values.update(overrides)
    return WalkingGains(**values)


class ControllerState(eqx.Module):
    """state: index into `STATES`; time: t since push-off began [s]; elapsed: time in the
    current state [s]; start: (K_p, K_d, theta_d) in use at the last switch, shape [3, 2];
    current: the (K_p, K_d, theta_d) of the last tick, shape [3, 2]."""

    state: Int[Array, ""]
    time: Scalar
    elapsed: Scalar
    start: Float[Array, "3 2"]
    current: Float[Array, "3 2"]


class WalkingController(eqx.Module):
    """The finite-state impedance controller.

    Attributes:
        gains: `WalkingGains`.
        trajectory: reference knee and ankle angles over one stride at uniform phase
            (0 = heel strike) [rad], shape [phase, 2].
    """

    gains: WalkingGains
    trajectory: Float[Array, "phase 2"]

    def push_off_phase(self) -> Scalar:
        """phi_po: the first reference phase of stance where the ankle reaches q_a,po [1]."""
        ankle = self.trajectory[:, ANKLE]
        n = ankle.shape[0]
        first_half = jnp.arange(n) < n // 2  # stance dorsiflexion, not the swing's
        index = jnp.argmax((ankle >= self.gains.push_off_angle) & first_half)
        return index / n

    def desired(self, time, phase_po) -> tuple[Float[Array, " 2"], Float[Array, " 2"]]:
        """Time-based theta_d(t) [rad] and its rate [rad/s] for push-off and swing."""
        g = self.gains
        n = self.trajectory.shape[0]
        rate = (1.0 - phase_po) / g.touchdown_time  # phase per second
        phase = phase_po + rate * jnp.clip(time, 0.0, g.touchdown_time)
        grid = jnp.arange(n + 1) / n
        closed = jnp.concatenate([self.trajectory, self.trajectory[:1]], axis=0)
        angle = jnp.stack([jnp.interp(phase, grid, closed[:, j]) for j in range(2)])
        slope = jnp.diff(closed, axis=0) * n  # d theta / d phase on each interval
        k = jnp.clip(jnp.floor(phase * n).astype(int), 0, n - 1)
        return angle, slope[k] * rate

    def init(self, position: Float[Array, " 2"], state: int = EARLY_STANCE) -> ControllerState:
        """Start in `state` (early stance at heel strike by default) with its gains."""
        g = self.gains
        row = min(state, SWING)
        target = jnp.stack([g.stiffness[row], g.damping[row], g.equilibrium[min(row, 1)]])
        zero = jnp.zeros((), dtype=target.dtype)
        return ControllerState(jnp.asarray(state), zero, zero, target, target)

    def step(
        self,
        state: ControllerState,
        position: Float[Array, " 2"],
        velocity: Float[Array, " 2"],
        sample_period: float,
        phase_po: Scalar | None = None,
    ) -> tuple[ControllerState, Float[Array, " 2"]]:
        """One tick: (new state, knee and ankle torque [N m]).

        `phase_po` (`push_off_phase()`) may be passed in to compute it once per trial.
        """
        g = self.gains
        phase_po = self.push_off_phase() if phase_po is None else phase_po
        s, time = state.state, state.time + sample_period
        elapsed = state.elapsed + sample_period
        ankle = position[ANKLE]
        leave = jnp.select(
            [s == EARLY_STANCE, s == MID_STANCE, s == PUSH_OFF, s == SWING],
            [
                ankle >= g.mid_stance_angle,
                ankle >= g.push_off_angle,
                time >= g.push_off_time,
                time >= g.swing_time,
            ],
            time >= g.touchdown_time,
        )
        s = jnp.where(leave, (s + 1) % 5, s)
        time = jnp.where(leave & (s == PUSH_OFF), 0.0, time)
        elapsed = jnp.where(leave, 0.0, elapsed)
        start = jnp.where(leave, state.current, state.start)

        reference, reference_rate = self.desired(time, phase_po)
        row = jnp.where(s == TOUCHDOWN, EARLY_STANCE, jnp.minimum(s, SWING))
        timed = (s == PUSH_OFF) | (s == SWING)
        theta_d = jnp.where(timed, reference, g.equilibrium[jnp.minimum(row, 1)])
        theta_rate = jnp.where(timed, reference_rate, 0.0)
        target = jnp.stack([g.stiffness[row], g.damping[row], theta_d])
        duration = jnp.where(s == TOUCHDOWN, g.touchdown_time - g.swing_time, g.transition_time)
        current = blend(start, target, elapsed, duration)
        # d theta_d / dt of the blended set point: the spline's own rate plus the target's.
        tau = elapsed / duration
        rate = (theta_d - start[2]) * smoothstep_slope(tau) / duration
        rate = rate + smoothstep(tau) * theta_rate
        kp, kd, setpoint = current
        torque = kp * (setpoint - position) + kd * (rate - velocity)
        return ControllerState(s, time, elapsed, start, current), torque

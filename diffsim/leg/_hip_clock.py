"""The prescribed hip's clock (its gait phase rate), locked to the walking controller."""

from __future__ import annotations

import jax.numpy as jnp

from ._walking_controller import MID_STANCE, WalkingGains

HIP_WAIT = 0.1  # phase past phi_po by which the hip has slowed to wait for push-off [1]
HIP_CREEP = 0.25  # share of the nominal phase rate the waiting hip keeps [1]
HIP_COUPLING = 20.0  # 1/s: how fast the hip's phase catches up with the controller's


def hip_phase_rate(state, time, stride_phase, gains: WalkingGains, phase_po, period: float):
    """d(phase)/dt of the hip's clock [1/s], locked to the controller.

    In early and mid-stance the hip runs at the nominal 1 / period, slowing to HIP_CREEP of
    it HIP_WAIT past phi_po until the ankle triggers push-off (never to a stop: the body's
    progress is what dorsiflexes the ankle, and a stopped hip left the ankle short of
    q_a,po for good at 1.6 m/s); from push-off on it follows the
    controller's time-based phase phi_po + (1 - phi_po) t / t_td (so the swing trajectories
    and the hip agree and heel strike ends the touchdown state), pulled in by HIP_COUPLING.
    Where a prosthesis user adapts to the device, this is the adaptation.
    """
    stance = state <= MID_STANCE
    waiting = jnp.clip((phase_po + HIP_WAIT - stride_phase) / HIP_WAIT, HIP_CREEP, 1.0)
    timed_rate = (1.0 - phase_po) / gains.touchdown_time
    controller_phase = phase_po + timed_rate * jnp.clip(time, 0.0, gains.touchdown_time)
    timed = jnp.where(time < gains.touchdown_time, timed_rate, 0.0) + HIP_COUPLING * (
        controller_phase - stride_phase
    )
    return jnp.where(stance, waiting / period, jnp.maximum(timed, 0.0))

"""`gpu.py` with the integrator's step before c052391 (a whole step of Coulomb friction
against the end velocity, no located reversal), for a same-card baseline of what locating
reversals costs:

    python benchmarks/gpu_plain_proximal.py --batches 100000,1000000 --substeps 1,10 --unroll 8

The options are gpu.py's. Not a diffsim model: its trajectories are a sawtooth in the
parameters (see `diffsim._integrator`).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import diffsim._simulate as simulate_module  # noqa: E402
from diffsim import friction  # noqa: E402
from diffsim._integrator import JointState, soft_threshold  # noqa: E402


def plain_substep(joint, state, torque, dt):
    q, v = state.position, state.velocity
    bristle, smooth, slip = friction.model(joint.friction).step(joint, state.bristle, v, dt)
    explicit = (
        torque - joint.offset + joint.conservative_torque(q) + joint.stop_torque(q, v) - smooth
    )
    momentum = soft_threshold(joint.total_inertia * v + dt * explicit, dt * slip)
    v_next = momentum / (joint.total_inertia + dt * joint.total_damping)
    return JointState(q + dt * v_next, v_next, bristle)


if __name__ == "__main__":
    simulate_module.substep = plain_substep
    import gpu

    sys.argv = ["gpu.py", *sys.argv[1:]]
    raise SystemExit(gpu.main())

"""How much work an input may ask for, checked before anything is allocated.

A horizon of 1e7 s at 1 kHz, 1e8 substeps or a million posterior samples are each a number
in a file or an option; simulated, they are hundreds of gigabytes (an OOM kill, not an
answer). `check_size` refuses them with the product that is too large, before any work.
"""

from __future__ import annotations

from ._errors import InputError

MAX_SAMPLES = 10**8  # samples of one simulated trial (as `diffsim simulate --duration` allows)
MAX_STEPS = 10**9  # integrator steps: samples x substeps x trajectories simulated together


def check_size(samples: float, substeps: int = 1, batch: int = 1, *, what: str) -> None:
    """`InputError` if `samples` (of one trajectory) x `substeps` x `batch` (trajectories)
    is beyond what diffsim simulates; `what` names the inputs that set them."""
    steps = float(samples) * substeps * batch
    if samples > MAX_SAMPLES or steps > MAX_STEPS:
        raise InputError(
            f"{what}: {float(samples):.3g} samples x {substeps} substeps x {batch} "
            f"trajectories = {steps:.3g} integrator steps, beyond the {MAX_SAMPLES:.0e} "
            f"samples and {MAX_STEPS:.0e} steps diffsim simulates"
        )

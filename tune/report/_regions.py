"""regions_figure: the passive and stable (K_p, K_d) regions, with the chosen gains marked.

Passive gains lie below the line K_p (T/2 + T_d) + |K_d| = b - delta; for each human stiffness
K_h the stable gains lie left of the curve K_p,max(K_d) from the exact root test (as in
Elery Appendix B, where the plot has K_p on one axis and K_d on the other).
"""

from __future__ import annotations

from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np

from .._loop import SampledLoop
from .._options import HUMAN_STIFFNESS


def stability_boundary(loop: SampledLoop, kd: np.ndarray, human_stiffness: float) -> np.ndarray:
    """K_p,max [N m/rad] at each K_d [N m s/rad] (`SampledLoop.stability_limit`)."""
    return np.asarray(loop.stability_limit(jnp.asarray(kd), human_stiffness))


def regions_figure(
    loop: SampledLoop,
    *,
    kp: float | None = None,
    kd: float | None = None,
    human_stiffness: Sequence[float] = HUMAN_STIFFNESS,
    margin: float = 0.0,
    kd_max: float | None = None,
    title: str | None = None,
    joint: str = "rotary",
):
    """A matplotlib Figure of the passive region and the stable regions for each K_h.

    Args:
        loop: the joint's sampled loop (`SampledLoop.from_joint`: total inertia and damping,
            tick, delay, human damping), as `diffsim passivity` and `tune` judge it.
        kp, kd: gains to mark (optional).
        human_stiffness: K_h [N m/rad] values, one boundary each.
        margin: passivity margin delta drawn as a second, dashed line.
        kd_max: top of the K_d axis (default: a few times b and the marked K_d).
        joint: "rotary" or "prismatic": the axes' units (N m/rad or N/m, ...).
    """
    from matplotlib.figure import Figure

    from diffsim._units import impedance_units

    u = impedance_units(joint)
    damping = float(loop.damping)
    top = kd_max or max(3 * damping, 1.5 * (kd or 0.0), 1e-3)
    kd_grid = np.linspace(0.0, top, 121)
    fig = Figure(figsize=(6.4, 4.8), layout="constrained")
    ax = fig.add_subplot()
    passive = np.maximum(np.asarray(loop.passivity_limit(kd_grid)), 0.0)
    ax.fill_betweenx(kd_grid, 0, passive, color="tab:green", alpha=0.25, label="passive")
    if margin > 0:
        ax.plot(
            np.maximum(np.asarray(loop.passivity_limit(kd_grid, margin=margin)), 0.0),
            kd_grid,
            "g--",
            lw=1,
            label=f"passive with margin {margin:g}",
        )
    right = float(np.max(passive))
    for kh in human_stiffness:
        boundary = stability_boundary(loop, kd_grid, kh)
        finite = np.isfinite(boundary)
        ax.plot(
            boundary[finite],
            kd_grid[finite],
            lw=1.5,
            label=f"stability limit (stable left), K_h = {kh:g} {u.stiffness}",
        )
        if finite.any():
            right = max(right, float(np.max(boundary[finite])))
    if kp is not None and kd is not None:
        ax.plot([kp], [kd], "k*", ms=12, label="gains")
        right = max(right, kp)
    ax.set_xlim(0, 1.1 * right if right > 0 else 1.0)
    ax.set_ylim(0, top)
    ax.set_xlabel(f"K_p [{u.stiffness}]")
    ax.set_ylabel(f"K_d [{u.damping}]")
    period = loop.sample_period
    ax.set_title(title or f"b = {damping:.3g} {u.damping}, T = {period * 1e3:g} ms")
    if kd is not None and kd >= damping:
        ax.text(
            0.02,
            0.98,
            f"K_d = {kd:.3g} >= b: no K_p is passive at this K_d",
            transform=ax.transAxes,
            va="top",
            fontsize="small",
        )
    ax.legend(fontsize="small", loc="best")
    return fig

"""Figures of an identified model, drawn from MODEL.json (and its posterior `.npz`).

Each function returns a `matplotlib.figure.Figure` drawn on the Agg canvas (no pyplot, so no
global state and no display): fit overlays with residuals, the Bode plot of a chirp, posterior
predictive bands, the corner plot and the trace plots. `png(figure)` encodes one. The corner
plot is written here with matplotlib (a histogram grid): one function, no new dependency.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

_MEASURED = dict(color="0.2", lw=0.8)
_MODEL = dict(color="tab:orange", lw=1.0)
_BAND = "tab:blue"


def png(figure: Figure, *, dpi: int = 110) -> bytes:
    """The figure as PNG bytes."""
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi)
    return buffer.getvalue()


def fit_overlay(trace: Mapping, *, title: str, unit: str, band: Mapping | None = None) -> Figure:
    """Measured against simulated position above; below, on its own scale, the residual
    (measured - simulated) and the posterior band about the simulation, where a fit close
    enough to hide one line under the other still shows its difference."""
    t = np.asarray(trace["time"])
    measured, predicted = np.asarray(trace["measured"]), np.asarray(trace["predicted"])
    fig = Figure(figsize=(8.0, 4.6), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(2.0, 1.2))
    # Measured wide and light under the simulation drawn thin and dashed: both stay visible.
    top.plot(t, measured, label="measured", color="0.6", lw=3.2, alpha=0.6)
    top.plot(t, predicted, label="simulated (least squares)", **{**_MODEL, "ls": "--", "lw": 1.1})
    top.set_ylabel(f"position [{unit}]")
    top.set_title(title)
    top.legend(fontsize="small", loc="best")
    if band is not None:
        tb = np.asarray(band["time"])
        about = np.interp(tb, t, predicted)
        bottom.fill_between(
            tb,
            np.asarray(band["q05"]) - about,
            np.asarray(band["q95"]) - about,
            color=_BAND,
            alpha=0.35,
            lw=0,
            label="posterior 90 % band - simulated",
        )
    bottom.plot(t, measured - predicted, color="tab:red", lw=0.6, label="measured - simulated")
    bottom.axhline(0.0, color="0.5", lw=0.5)
    bottom.set_ylabel(f"residual [{unit}]")
    bottom.set_xlabel("time [s]")
    bottom.legend(fontsize="x-small", loc="best")
    return fig


def bode(
    response: Mapping,
    *,
    title: str,
    inertia: float | None = None,
    damping: float | None = None,
    first_order: Mapping | None = None,
) -> Figure:
    """Measured H1 (torque to velocity) against the identified 1 / (J s + b), with coherence."""
    f = np.asarray(response["frequency"])
    fig = Figure(figsize=(8.0, 6.0), layout="constrained")
    mag, phase, coherence = fig.subplots(3, 1, sharex=True, height_ratios=(2, 1.4, 1))
    mag.semilogx(f, response["magnitude_db"], label="measured (H1)", **_MEASURED)
    phase.semilogx(f, response["phase_deg"], **_MEASURED)
    models = []
    if inertia is not None and damping is not None:
        models.append(("identified model 1/(J s + b)", inertia, damping, _MODEL))
    if first_order:
        models.append(
            (
                "frequency-response fit",
                first_order["inertia"],
                first_order["damping"],
                dict(color="tab:green", lw=1.0, ls="--"),
            )
        )
    for label, j, b, style in models:
        h = 1.0 / (j * 2j * np.pi * f + b)
        mag.semilogx(f, 20 * np.log10(np.abs(h)), label=label, **style)
        phase.semilogx(f, np.degrees(np.angle(h)), **style)
    coherence.semilogx(f, response["coherence"], color="tab:purple", lw=0.8)
    coherence.set_ylim(0, 1.05)
    # Above the excited band the estimate is noise: show it only up to 1.5 x the last
    # frequency of coherence >= 0.5.
    good = f[np.asarray(response["coherence"]) >= 0.5]
    if good.size:
        coherence.set_xlim(f.min(), min(f.max(), 1.5 * good.max()))
    mag.set_ylabel("magnitude [dB]")
    phase.set_ylabel("phase [deg]")
    coherence.set_ylabel("coherence")
    coherence.set_xlabel("frequency [Hz]")
    mag.set_title(title)
    mag.legend(fontsize="small", loc="best")
    return fig


def predictive(band: Mapping, trace: Mapping | None, *, title: str, unit: str) -> Figure:
    """Posterior predictive: the model band, the band with noise, and the measurement."""
    t = np.asarray(band["time"])
    fig = Figure(figsize=(8.0, 3.2), layout="constrained")
    ax = fig.subplots()
    ax.fill_between(
        t,
        band["predictive_q05"],
        band["predictive_q95"],
        color=_BAND,
        alpha=0.18,
        lw=0,
        label="90 % predictive (with noise)",
    )
    ax.fill_between(
        t, band["q05"], band["q95"], color=_BAND, alpha=0.45, lw=0, label="90 % model (parameters)"
    )
    ax.plot(t, band["q50"], color=_BAND, lw=0.8, label="posterior median")
    if trace is not None:
        ax.plot(trace["time"], trace["measured"], label="measured", **_MEASURED)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"position [{unit}]")
    ax.set_title(f"{title}: {band['draws']} posterior draws")
    ax.legend(fontsize="small", loc="best")
    return fig


def corner(
    samples: np.ndarray, names: Sequence[str], *, reference: Sequence[float] | None = None
) -> Figure:
    """Marginal histograms on the diagonal, pairwise 2-D histograms below; `reference` (the
    least-squares values) marked. `names` label the axes (give them with their units)."""
    p = len(names)
    size = min(1.9 * p, 13.0)
    fig = Figure(figsize=(size, size), layout="constrained")
    axes = np.atleast_2d(fig.subplots(p, p, squeeze=False))
    for i in range(p):
        for j in range(p):
            ax = axes[i, j]
            if j > i:
                ax.set_axis_off()
                continue
            if i == j:
                ax.hist(samples[:, i], bins=40, color=_BAND, histtype="stepfilled", alpha=0.6)
                q = np.quantile(samples[:, i], (0.05, 0.5, 0.95))
                for v, ls in zip(q, (":", "-", ":"), strict=True):
                    ax.axvline(v, color="k", lw=0.7, ls=ls)
                ax.set_yticks([])
            else:
                ax.hist2d(samples[:, j], samples[:, i], bins=35, cmap="Blues")
            if reference is not None:
                ax.axvline(reference[j], color="tab:orange", lw=0.8)
                if i != j:
                    ax.axhline(reference[i], color="tab:orange", lw=0.8)
            ax.tick_params(labelsize=6)
            if i == p - 1:
                ax.set_xlabel(names[j], fontsize=7)
            else:
                ax.set_xticklabels([])
            if j == 0 and i > 0:
                ax.set_ylabel(names[i], fontsize=7)
            elif j > 0:
                ax.set_yticklabels([])
    return fig


def trace_plot(trace: np.ndarray, steps: np.ndarray, names: Sequence[str], *, burn: int) -> Figure:
    """Every walker's path [steps, walkers, p] per parameter; the burn-in shaded. `names`
    label the axes (give them with their units)."""
    p = len(names)
    fig = Figure(figsize=(8.0, 1.3 * p + 0.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(p, 1, sharex=True, squeeze=False)[:, 0])
    for i, ax in enumerate(axes):
        ax.plot(steps, trace[:, :, i], color="k", alpha=0.15, lw=0.5)
        ax.axvspan(0, burn, color="tab:red", alpha=0.1)
        ax.set_ylabel(names[i], fontsize=7)
        ax.tick_params(labelsize=7)
    axes[0].set_title("walkers (shaded: burn-in, discarded)")
    axes[-1].set_xlabel("step")
    return fig


def selection_table(criteria: Mapping[str, Mapping], chosen: str) -> tuple[list[str], list[list]]:
    """(header, rows) of the model-selection table: AIC, BIC and their differences."""
    best = min(c["bic"] for c in criteria.values())
    header = ["friction model", "free terms", "AIC", "BIC", "delta BIC", "chosen"]
    rows = [
        [
            m,
            c["parameters"],
            f"{c['aic']:.1f}",
            f"{c['bic']:.1f}",
            f"{c['bic'] - best:.1f}",
            "yes" if m == chosen else "",
        ]
        for m, c in sorted(criteria.items(), key=lambda mc: mc[1]["bic"])
    ]
    return header, rows

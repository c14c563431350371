"""model_report(MODEL.json, posterior samples) -> HTML: what a person reads first, then numbers.

Sections, in order: a summary table (value, unit, std, intervals, identifiable or not) and
every warning; fit overlays with residuals per trial and per validation trial; the Bode plot
of each chirp; the posterior (diagnostics, corner, traces, predictive bands); the
model-selection table; the gains (when given); the remaining numbers.

Everything is drawn from MODEL.json (decimated traces, frequency responses: `identify._traces`)
and the `.npz` of samples, so the report needs neither the recordings nor JAX.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from identify._selection import CORRELATION_LIMIT

from . import _figures as F
from ._format import cell, image
from ._html import Paragraph, Section, Table, Warnings, render

_CORNER_MAX = 8
_SIGNED = ("offset", "gravity_angle")


def identifiability(document: Mapping[str, Any]) -> dict[str, str]:
    """name -> "yes", "fixed" or "no (why)" for each parameter."""
    free = list(document.get("free", []))
    correlation = document.get("correlation") or []
    out = {}
    for name, entry in document["parameters"].items():
        if entry.get("fixed"):
            out[name] = "fixed"
            continue
        value, std = entry.get("value"), entry.get("std")
        reasons = []
        if name in free and correlation:
            i = free.index(name)
            for j, other in enumerate(free):
                rho = correlation[i][j]
                if j != i and rho is not None and abs(rho) > CORRELATION_LIMIT:
                    reasons.append(f"correlation {rho:+.2f} with {other}")
        spread = entry.get("posterior", {}).get("std", std)
        # A signed term (offset, gravity_angle) may well be zero: only magnitudes are judged.
        if spread is None or (name not in _SIGNED and value and spread > 0.5 * abs(value)):
            reasons.append("std above half the value")
        out[name] = "no (" + "; ".join(reasons) + ")" if reasons else "yes"
    return out


def summary_table(document: Mapping[str, Any]) -> Table:
    posterior = any("posterior" in e for e in document["parameters"].values())
    bootstrap = document.get("uncertainty", {}).get("estimator") == "bootstrap"
    interval = "95 % interval (bootstrap)" if bootstrap else "95 % interval (least squares)"
    header = ["parameter", "value", "unit", "std", interval]
    if posterior:
        header += ["posterior mean", "posterior std", "90 % credible interval"]
    header.append("identifiable")
    ok = identifiability(document)
    rows = []
    for name, e in document["parameters"].items():
        ci = e.get("ci95") or [None, None]
        row = [
            name,
            cell(e["value"], 6),
            e.get("unit", ""),
            "fixed" if e.get("fixed") else cell(e.get("std")),
            "-" if e.get("fixed") else f"[{cell(ci[0])}, {cell(ci[1])}]",
        ]
        if posterior:
            p = e.get("posterior")
            row += (
                [cell(p["mean"], 6), cell(p["std"]), f"[{cell(p['q05'])}, {cell(p['q95'])}]"]
                if p
                else ["-", "-", "-"]
            )
        rows.append(row + [ok[name]])
    caption = "identified parameters (SI units)"
    if document.get("per_unit_inertia"):
        caption = (
            "identified parameters per unit inertia (SI units divided by the inertia's): no "
            "trial applies a torque, so the torque scale is unknown; the inertia is fixed to 1 "
            "and every torque term is its ratio to the inertia"
        )
    return Table(header, rows, caption=caption)


def _metrics_table(document) -> Table:
    header = [
        "trial",
        "kind",
        "role",
        "samples",
        "fit [%]",
        "RMSE",
        "relative error [%]",
        "Ljung-Box p (whiteness)",
        "free-run fit [%]",
        "free-run RMSE",
    ]
    rows = []
    for role, trials in (
        ("fitted", document.get("trials", [])),
        ("validation", document.get("validation", [])),
    ):
        for t in trials:
            m = t.get("metrics", {})
            rows.append(
                [
                    t["name"],
                    t.get("kind", ""),
                    role,
                    t.get("samples", ""),
                    cell(m.get("fit_percent")),
                    cell(m.get("rmse")),
                    cell(m.get("relative_error_percent")),
                    _ljung_box(m.get("ljung_box", {}).get("p_value")),
                    cell(t.get("free_run", {}).get("fit_percent")),
                    cell(t.get("free_run", {}).get("rmse")),
                ]
            )
    return Table(
        header,
        rows,
        caption="fit metrics of the simulated position: over the shooting segments, and a "
        "free run of the whole trial from its fitted initial state. Ljung-Box p: the chance of "
        "residuals this autocorrelated were they white noise; near 0 (as with most real logs), "
        "they hold structure the model does not explain (unmodelled dynamics, coloured noise), "
        "so the plain Gauss-Newton std would be too narrow: the intervals shown allow for it "
        "(HAC covariance widened to the segment jackknife, or the bootstrap)",
    )


def _ljung_box(p) -> str:
    if isinstance(p, int | float) and 0 <= p < 1e-15:
        return "< 1e-15"  # the chi-square tail underflows: "0" would read as exact
    return cell(p, 3)


def all_warnings(document: Mapping[str, Any]) -> list[str]:
    """Every warning of the fit and of the chain, then the notes."""
    out = list(document.get("warnings", []))
    out += [f"MCMC: {w}" for w in document.get("mcmc", {}).get("warnings", [])]
    out += [f"note: {n}" for n in document.get("notes", [])]
    return out


def _overlays(document, unit: str) -> list:
    blocks = []
    predictive = document.get("mcmc", {}).get("predictive", {})
    for role, trials in (
        ("trial", document.get("trials", [])),
        ("validation trial", document.get("validation", [])),
    ):
        for t in trials:
            if "trace" not in t:
                blocks.append(Paragraph(f"{role} {t['name']}: no trace stored in MODEL.json"))
                continue
            band = predictive.get(t["name"]) if role == "trial" else None
            figure = F.fit_overlay(
                t["trace"], title=f"{role} {t['name']} ({t.get('kind', '')})", unit=unit, band=band
            )
            blocks.append(
                image(
                    figure,
                    f"{role} {t['name']}: measured and simulated position; below, on its own "
                    "scale, the residual and (with a posterior) the 90 % band about the "
                    "simulation",
                )
            )
    return blocks


def _bode(document) -> list:
    blocks = []
    values = {n: e["value"] for n, e in document["parameters"].items()}
    for name, fr in document.get("frequency_response", {}).items():
        if "measured" not in fr:
            continue
        fit = fr if "inertia" in fr else None
        figure = F.bode(
            fr["measured"],
            title=f"chirp {name}: torque to velocity",
            inertia=values.get("inertia"),
            damping=values.get("damping"),
            first_order=fit,
        )
        blocks.append(
            image(
                figure,
                f"{name}: measured frequency response (H1) against the "
                "identified linear part, coherence below",
            )
        )
        if fit:
            blocks.append(
                Paragraph(
                    f"first-order fit over {cell(fr['band_hz'][0])} to {cell(fr['band_hz'][1])} Hz: "
                    f"J = {cell(fr['inertia'])}, b = {cell(fr['damping'])}, DC gain "
                    f"{cell(fr['dc_gain_db'])} dB, corner {cell(fr['corner_frequency'])} rad/s"
                )
            )
    return blocks


def _posterior(document, samples: Mapping[str, np.ndarray] | None) -> list:
    mcmc = document["mcmc"]
    names = [str(n) for n in samples["names"]] if samples is not None else []
    tau, ess = mcmc.get("autocorrelation_time", {}), mcmc.get("effective_sample_size", {})
    blocks = [
        Paragraph(
            f"emcee ensemble sampler: {mcmc['walkers']} walkers, {mcmc['steps']} steps, "
            f"burn-in {mcmc['burn_in']} discarded, thinned by {mcmc['thin']}: "
            f"{mcmc['samples']} samples; mean acceptance fraction "
            f"{mcmc['acceptance_fraction']:.2f}; likelihood {mcmc['likelihood']['noise']}; "
            f"the chain spans {mcmc['steps_per_autocorrelation_time']:.0f} autocorrelation "
            f"times of its slowest coordinate (at least 50 wanted for reliable estimates)."
        ),
        Table(
            ["parameter", "autocorrelation time [steps]", "effective samples", "prior"],
            [
                [n, cell(tau.get(n)), cell(ess.get(n)), _prior_text(mcmc.get("priors", {}).get(n))]
                for n in tau
            ],
            caption="chain diagnostics",
        ),
    ]
    if samples is None:
        return blocks + [
            Paragraph(
                f"samples file {mcmc.get('samples_file')} not found: no corner or trace plots"
            )
        ]
    values = {n: e["value"] for n, e in document["parameters"].items()}
    shown = names[:_CORNER_MAX]
    reference = [values.get(n, math.nan) for n in shown]
    blocks.append(
        image(
            F.corner(
                samples["samples"][:, : len(shown)],
                _labels(shown, samples, document),
                reference=reference,
            ),
            "posterior corner plot (orange: least-squares values; dotted: 5 and 95 % quantiles)",
        )
    )
    blocks.append(
        image(
            F.trace_plot(
                samples["trace"],
                samples["trace_steps"],
                _labels(names, samples, document),
                burn=int(mcmc["burn_in"]),
            ),
            "trace plots: every walker's path per parameter (SI units)",
        )
    )
    unit = "m" if document.get("joint") == "prismatic" else "rad"
    traces = {t["name"]: t.get("trace") for t in document.get("trials", [])}
    for name, band in mcmc.get("predictive", {}).items():
        blocks.append(
            image(
                F.predictive(band, traces.get(name), title=name, unit=unit),
                f"{name}: posterior predictive bands",
            )
        )
    return blocks


def _labels(names, samples, document) -> list[str]:
    """ "name [unit]" for the axes: the samples file's units, else MODEL.json's."""
    units = {}
    if "units" in samples:
        all_names = [str(n) for n in samples["names"]]
        units = dict(zip(all_names, [str(u) for u in samples["units"]], strict=False))
    position = "m" if document.get("joint") == "prismatic" else "rad"
    out = []
    for n in names:
        unit = units.get(n) or document["parameters"].get(n, {}).get("unit")
        if unit is None and n.startswith("noise_std."):
            unit = position
        out.append(f"{n} [{unit}]" if unit else n)
    return out


def _prior_text(spec) -> str:
    if not spec:
        return "-"
    args = ", ".join(f"{k}={cell(v)}" for k, v in spec.items() if k != "distribution")
    return f"{spec['distribution']}({args})"


def _numbers(document) -> list:
    blocks = []
    free = document.get("free", [])
    if free and document.get("correlation"):
        rows = [
            [n] + [cell(v, 3) for v in row]
            for n, row in zip(free, document["correlation"], strict=True)
        ]
        blocks.append(
            Table([""] + free, rows, caption="correlation of the least-squares estimates")
        )
    optimiser = document.get("optimiser", {})
    if optimiser:
        blocks.append(Table(["optimiser", "value"], [[k, str(v)] for k, v in optimiser.items()]))
    return blocks


def model_report(
    document: Mapping[str, Any],
    *,
    samples: Mapping[str, np.ndarray] | None = None,
    gains: Section | None = None,
    title: str | None = None,
) -> str:
    """The HTML page of a MODEL.json (with its posterior samples, and a gains section)."""
    unit = "m" if document.get("joint") == "prismatic" else "rad"
    trials = ", ".join(t["name"] for t in document.get("trials", []))
    intro = (
        f"{document.get('joint', 'rotary')} joint, {document.get('friction')} friction, "
        f"fitted to {trials or 'no trials'}"
    )
    sections = [
        Section(
            "Summary",
            [
                Paragraph(intro + "; " + document["adequacy"]["verdict"] + ".")
                if document.get("adequacy", {}).get("verdict")
                else Paragraph(intro + "."),
                summary_table(document),
                _metrics_table(document),
            ],
        )
    ]
    warnings = all_warnings(document)
    sections.append(
        Section("Warnings", [Warnings(warnings) if warnings else Paragraph("no warnings")])
    )
    sections.append(Section("Fit overlays", _overlays(document, unit)))
    bode = _bode(document)
    if bode:
        sections.append(Section("Frequency response", bode))
    if "mcmc" in document:
        sections.append(Section("Posterior", _posterior(document, samples)))
    if document.get("criteria"):
        header, rows = F.selection_table(document["criteria"], document.get("friction", ""))
        sections.append(
            Section(
                "Model selection",
                [
                    Table(
                        header,
                        rows,
                        caption=(
                            "information criteria of each friction model fitted (least BIC chosen)"
                        ),
                    )
                ],
            )
        )
    if gains is not None:
        sections.append(gains)
    sections.append(Section("Numbers", _numbers(document)))
    return render(title or "diffsim model report", sections, subtitle=intro)

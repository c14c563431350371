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
from ._html import Image, Paragraph, Section, Table, Warnings, render

_CORNER_MAX = 8
_SIGNED = ("offset", "gravity_angle")


def _g(value, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}g}"


def _image(figure, caption: str) -> Image:
    return Image(F.png(figure), caption=caption)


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
            _g(e["value"], 6),
            e.get("unit", ""),
            "fixed" if e.get("fixed") else _g(e.get("std")),
            "-" if e.get("fixed") else f"[{_g(ci[0])}, {_g(ci[1])}]",
        ]
        if posterior:
            p = e.get("posterior")
            row += (
                [_g(p["mean"], 6), _g(p["std"]), f"[{_g(p['q05'])}, {_g(p['q95'])}]"]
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
                    _g(m.get("fit_percent")),
                    _g(m.get("rmse")),
                    _g(m.get("relative_error_percent")),
                    _ljung_box(m.get("ljung_box", {}).get("p_value")),
                    _g(t.get("free_run", {}).get("fit_percent")),
                    _g(t.get("free_run", {}).get("rmse")),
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
    return _g(p, 3)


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
                _image(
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
            _image(
                figure,
                f"{name}: measured frequency response (H1) against the "
                "identified linear part, coherence below",
            )
        )
        if fit:
            blocks.append(
                Paragraph(
                    f"first-order fit over {_g(fr['band_hz'][0])} to {_g(fr['band_hz'][1])} Hz: "
                    f"J = {_g(fr['inertia'])}, b = {_g(fr['damping'])}, DC gain "
                    f"{_g(fr['dc_gain_db'])} dB, corner {_g(fr['corner_frequency'])} rad/s"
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
                [n, _g(tau.get(n)), _g(ess.get(n)), _prior_text(mcmc.get("priors", {}).get(n))]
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
        _image(
            F.corner(
                samples["samples"][:, : len(shown)],
                _labels(shown, samples, document),
                reference=reference,
            ),
            "posterior corner plot (orange: least-squares values; dotted: 5 and 95 % quantiles)",
        )
    )
    blocks.append(
        _image(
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
            _image(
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
    args = ", ".join(f"{k}={_g(v)}" for k, v in spec.items() if k != "distribution")
    return f"{spec['distribution']}({args})"


def _numbers(document) -> list:
    blocks = []
    free = document.get("free", [])
    if free and document.get("correlation"):
        rows = [
            [n] + [_g(v, 3) for v in row]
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


# What the baseline is, by where tune took it from ("baseline_source" in GAINS.json).
_BASELINE = {
    "model": "baseline: the gains of the controller in MODEL.json, which tuning started from",
    "default": "baseline: tune's default start, which tuning started from (track: K_p at half "
    "the passive limit 2b/T, no damping or feed-forward; impedance: the target stiffness "
    "and damping set directly as gains)",
}
# Performance terms that repeat another one when nothing is penalised (tune._objectives).
_SAME_AS = {"cost": ("rmse", "impedance_error"), "objective": ("cost",)}


def _performance_unit(name: str, u) -> str:
    return {
        "rmse": u.angle,
        "max_error": u.angle,
        "cost": "",
        "objective": "",
        "peak_torque": u.torque,
        "peak_velocity": f"{u.angle}/s",
        "impedance_error": "1 (relative)",
        "penalty": "excess over the limits (0: within)",
    }.get(name, "")


def _performance_rows(tuned: Mapping, baseline: Mapping, u) -> list[list[str]]:
    rows = []
    for name, value in tuned.items():
        if not isinstance(value, int | float):
            continue
        twins = [t for t in _SAME_AS.get(name, ()) if t in tuned]
        if any(tuned[t] == value and baseline.get(t) == baseline.get(name) for t in twins):
            continue  # equal to the row it repeats (no penalty): shown once
        rows.append(
            [name.replace("_", " "), _g(value), _g(baseline.get(name)), _performance_unit(name, u)]
        )
    return rows


def _constraint_rows(constraints: Mapping) -> list[list[str]]:
    rows = []
    for name, c in constraints.items():
        if not isinstance(c, Mapping):
            rows.append([name.replace("_", " "), str(c), "", "", ""])
            continue
        details = []
        if c.get("required_margin") is not None:
            details.append(f"required {_g(c['required_margin'])}")
        if c.get("gain_margin_db") is not None:
            details.append(f"gain margin {_g(c['gain_margin_db'], 3)} dB")
        if c.get("phase_margin_deg") is not None:
            details.append(f"phase margin {_g(c['phase_margin_deg'], 3)} deg")
        ok = c.get("ok")
        rows.append(
            [
                name.replace("_", " "),
                _g(c.get("margin")),
                c.get("unit", ""),
                "-" if ok is None else ("yes" if ok else "NO"),
                ", ".join(details),
            ]
        )
    return rows


def gains_section(gains: Mapping[str, Any], document: Mapping[str, Any] | None = None) -> Section:
    """The gains of a GAINS.json: tuned beside the baseline, the constraints and the task's
    performance as tables with units, and the passive and stable regions on the plant of the
    MODEL.json `document` (where the gains and the model have the terms)."""
    from diffsim._units import impedance_units

    joint = (document or {}).get("joint", "rotary")
    u = impedance_units(joint)
    baseline = gains.get("baseline", {})
    rows = [
        [n, _g(g.get("value")), _g(baseline.get(n, {}).get("value")), g.get("unit", "")]
        for n, g in gains.get("gains", {}).items()
    ]
    source = _BASELINE.get(gains.get("baseline_source"), "baseline: the gains tuning started from")
    blocks: list = [Table(["gain", "tuned", "baseline", "unit"], rows, caption=source)]
    constraints = gains.get("constraints")
    if isinstance(constraints, Mapping) and constraints:
        blocks.append(
            Table(
                ["constraint", "margin", "unit", "holds", "detail"],
                _constraint_rows(constraints),
                caption="constraints on the tuned gains: a margin >= 0 holds (passivity: "
                "b - K_p (T/2 + T_d) - |K_d|; stability: 1 - |z|max of the loop coupled to "
                "each human stiffness K_h; bounds: distance to the gain's box)",
            )
        )
    performance = gains.get("performance")
    if isinstance(performance, Mapping) and performance:
        blocks.append(
            Table(
                ["performance", "tuned", "baseline", "unit"],
                _performance_rows(performance, gains.get("baseline_performance") or {}, u),
                caption="the task simulated with each set of gains (objective = cost + "
                "penalty; rows equal to another are shown once)",
            )
        )
    figure = _regions(gains, document) if document is not None else None
    if figure is not None:
        blocks.append(_image(figure, "passive and stable gain regions, the gains marked"))
    return Section("Gains", blocks)


def regions_loop(gains: Mapping[str, Any], document: Mapping[str, Any]):
    """The `tune.SampledLoop` the region figure draws: the model's joint (total inertia and
    damping, motor terms reflected through the gear, its drive delay) at the gains' rate, as
    `diffsim passivity` and `tune` judge it; None without a K_p or a rate."""
    kp = gains.get("gains", {}).get("kp", {}).get("value")
    rate = gains.get("sample_rate")
    if kp is None or not rate:
        return None
    from diffsim.documents.model import parse_model

    from .._loop import SampledLoop  # JAX: only for a page with gains

    return SampledLoop.from_joint(parse_model(document).joint, 1.0 / rate)


def _regions(gains: Mapping[str, Any], document: Mapping[str, Any]):
    """The region figure of the gains' PD law on the model's plant; None where the gains lack
    a K_p or a rate."""
    loop = regions_loop(gains, document)
    if loop is None:
        return None
    from ._regions import regions_figure

    kp = gains["gains"]["kp"]["value"]
    kd = gains.get("gains", {}).get("kd", {}).get("value", 0.0)
    return regions_figure(loop, kp=kp, kd=kd, joint=document.get("joint", "rotary"))

"""gains_section(GAINS.json, MODEL.json) -> the report's section of tuned gains: tuned beside
the baseline, the constraints and the task's performance as tables with units, and the
passive and stable gain regions on the model's plant."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ._format import cell, image
from ._html import Section, Table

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
            [
                name.replace("_", " "),
                cell(value),
                cell(baseline.get(name)),
                _performance_unit(name, u),
            ]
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
            details.append(f"required {cell(c['required_margin'])}")
        if c.get("gain_margin_db") is not None:
            details.append(f"gain margin {cell(c['gain_margin_db'], 3)} dB")
        if c.get("phase_margin_deg") is not None:
            details.append(f"phase margin {cell(c['phase_margin_deg'], 3)} deg")
        ok = c.get("ok")
        rows.append(
            [
                name.replace("_", " "),
                cell(c.get("margin")),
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
        [n, cell(g.get("value")), cell(baseline.get(n, {}).get("value")), g.get("unit", "")]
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
        blocks.append(image(figure, "passive and stable gain regions, the gains marked"))
    return Section("Gains", blocks)


def _regions(gains: Mapping[str, Any], document: Mapping[str, Any]):
    """The region figure of the gains' PD law on the model's plant; None where either lacks a
    term (no kp, no rate, no inertia or damping)."""
    values = {n: e.get("value") for n, e in document["parameters"].items()}
    kp = gains.get("gains", {}).get("kp", {}).get("value")
    kd = gains.get("gains", {}).get("kd", {}).get("value", 0.0)
    rate = gains.get("sample_rate")
    if kp is None or not rate or not values.get("inertia") or values.get("damping") is None:
        return None
    from ._regions import regions_figure  # JAX: only for a page with gains

    return regions_figure(
        values["inertia"],
        values["damping"],
        1.0 / rate,
        kp=kp,
        kd=kd,
        joint=document.get("joint", "rotary"),
    )

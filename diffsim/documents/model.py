"""MODEL: the JSON that `identify` writes and `simulate`, `passivity`, `tune`, `export` and
`report` read.

    {"version": 1, "joint": "rotary", "friction": "stribeck",
     "parameters": {"inertia": {"value": 0.07, "unit": "kg m^2", "std": ..., "ci95": [lo, hi]},
                    ...},
     "controller": {"type": "pd", "sample_rate": 1000.0, "kp": 50.0, "kd": 1.0},
     "sensor": {"resolution": 0.000126, "noise_std": 1e-4}}

Parameter names are `Joint`, `Drive` and `HardStops` field names. Only "value" is read here;
the rest is for people and reports.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .. import controllers as C
from .._errors import InputError
from .._files import read_json
from .._joint import FRICTIONS, JOINT_KINDS, TERMS, Drive, HardStops, Joint, replace
from .._sensor import Sensor
from .._units import MAX_SAMPLE_RATE, parameter_unit

VERSION = 1

PARAMETER_NAMES = tuple(
    f.name
    for cls in (Joint, Drive, HardStops)
    for f in dataclasses.fields(cls)
    if f.name not in ("drive", "stops", "friction", "kind", "terms")
)

# Must be > 0 / >= 0 to be physical; others may take any finite sign.
_POSITIVE = {"inertia", "stribeck_velocity", "bristle_stiffness", "gear_ratio", "torque_limit"}
_NONNEGATIVE = {
    "damping",
    "coulomb",
    "static",
    "bristle_damping",
    "motor_inertia",
    "motor_damping",
    "motor_coulomb",
    "cogging_amplitude",
    "cogging_periods",
    "stop_stiffness",
    "stop_damping",
    "delay",
}
_MAY_BE_INFINITE = {"torque_limit", "lower_limit", "upper_limit"}
_MAX_DELAY = 10_000  # [controller samples]: the delay sizes a buffer carried every tick

CONTROLLERS: dict[str, type[C.AbstractController]] = {
    "playback": C.Playback,
    "pd": C.PD,
    "pi": C.PI,
    "cascade": C.Cascade,
    "admittance": C.Admittance,
    "friction_feedforward": C.FrictionFeedforward,
    "torque": C.TorqueControl,
}
_CONTROLLER_NAMES = {cls: name for name, cls in CONTROLLERS.items()}


@dataclasses.dataclass(frozen=True)
class Model:
    """A parsed model file: the joint, its controller (if any) and the controller's rate."""

    joint: Joint
    controller: C.AbstractController | None = None
    sample_rate: float | None = None
    sensor: Sensor | None = None
    document: Mapping[str, Any] = dataclasses.field(default_factory=dict)


def _check_value(name: str, value: Any, path) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise InputError(f"parameter {name!r}: value {value!r} is not a number", path=path)
    value = float(value)
    if math.isnan(value) or (math.isinf(value) and name not in _MAY_BE_INFINITE):
        raise InputError(f"parameter {name!r}: value {value} is not finite", path=path)
    if name in _POSITIVE and not value > 0:
        raise InputError(f"parameter {name!r}: value {value} must be > 0", path=path)
    if name in _NONNEGATIVE and value < 0:
        raise InputError(f"parameter {name!r}: value {value} must be >= 0", path=path)
    return value


def joint_from_parameters(
    parameters: Mapping[str, float], *, friction: str, kind: str, path=None
) -> Joint:
    """A `Joint` from name -> value, validated (InputError names the offending parameter)."""
    if friction not in FRICTIONS:
        raise InputError(f"friction {friction!r} is not one of {FRICTIONS}", path=path)
    if kind not in JOINT_KINDS:
        raise InputError(f"joint {kind!r} is not one of {JOINT_KINDS}", path=path)
    values = {}
    for name, value in parameters.items():
        if name not in PARAMETER_NAMES:
            raise InputError(f"unknown parameter {name!r}", path=path)
        values[name] = _check_value(name, value, path)
    if "delay" in values:
        if not (values["delay"].is_integer() and 0 <= values["delay"] <= _MAX_DELAY):
            raise InputError(
                f"parameter 'delay': value {values['delay']} must be a whole number of "
                f"controller samples from 0 to {_MAX_DELAY}",
                path=path,
            )
        values["delay"] = int(values["delay"])
    if values.get("lower_limit", -math.inf) >= values.get("upper_limit", math.inf):
        raise InputError(
            f"parameter 'lower_limit' {values['lower_limit']} must be below 'upper_limit' "
            f"{values['upper_limit']}",
            path=path,
        )
    return replace(Joint(friction=friction, kind=kind, terms=terms_for(values)), **values)


def terms_for(names) -> tuple[str, ...]:
    """The position-dependent terms a set of parameter names switches on (`Joint.terms`)."""
    triggers = {
        "gravity": {"gravity"},
        "cogging": {"cogging_amplitude"},
        "stops": {"lower_limit", "upper_limit"},
    }
    return tuple(term for term in TERMS if triggers[term] & set(names))


def joint_parameters(joint: Joint, names=None) -> dict[str, float]:
    """name -> float value of a joint's parameters (all of them by default)."""
    names = PARAMETER_NAMES if names is None else names
    out = {}
    for name in names:
        for holder in (joint, joint.drive, joint.stops):
            if hasattr(holder, name):
                out[name] = float(getattr(holder, name))
                break
    return out


def controller_from_spec(spec: Mapping[str, Any], *, path=None) -> C.AbstractController:
    """A controller from {"type": ..., gains..., "inner": {...}}."""
    if not isinstance(spec, Mapping):
        raise InputError(f"'controller' must be an object, got {spec!r}", path=path)
    spec = dict(spec)
    kind = spec.pop("type", None)
    if kind not in CONTROLLERS:
        raise InputError(f"controller type {kind!r} is not one of {tuple(CONTROLLERS)}", path=path)
    spec.pop("sample_rate", None)
    kwargs: dict[str, Any] = {}
    if "inner" in spec:
        if not isinstance(spec["inner"], Mapping):
            raise InputError(
                f"controller {kind!r}: 'inner' must be an object, got {spec['inner']!r}", path=path
            )
        kwargs["inner"] = controller_from_spec(spec.pop("inner"), path=path)
    for name, value in spec.items():
        if isinstance(value, bool) or not isinstance(value, int | float) or math.isnan(value):
            raise InputError(f"controller gain {name!r}: {value!r} is not a number", path=path)
        # An unlimited saturation is +inf; any other infinite gain is a mistake.
        if math.isinf(value) and not (name == "saturation" and value > 0):
            raise InputError(f"controller gain {name!r}: {value} is not finite", path=path)
        kwargs[name] = float(value)
    if "velocity_cutoff" in kwargs:
        kwargs["velocity"] = C.BackwardDifference(kwargs.pop("velocity_cutoff"))
    try:
        return CONTROLLERS[kind](**kwargs)
    except TypeError as e:
        raise InputError(f"controller {kind!r}: {e}", path=path) from None


def controller_spec(controller: C.AbstractController) -> dict[str, Any]:
    """The JSON-able spec of a controller (inverse of `controller_from_spec`)."""
    spec: dict[str, Any] = {"type": _CONTROLLER_NAMES[type(controller)]}
    for field in dataclasses.fields(controller):
        value = getattr(controller, field.name)
        if isinstance(value, C.AbstractController):
            spec[field.name] = controller_spec(value)
        elif isinstance(value, C.BackwardDifference):
            if math.isfinite(float(value.cutoff)):
                spec["velocity_cutoff"] = float(value.cutoff)
        else:
            spec[field.name] = float(value)
    return spec


def parse_model(document: Mapping[str, Any], *, path=None) -> Model:
    """Validate and parse a model document."""
    if not isinstance(document, Mapping):
        raise InputError("a model file must hold a JSON object", path=path)
    if document.get("version") != VERSION:
        raise InputError(f"version must be {VERSION}, got {document.get('version')!r}", path=path)
    params = document.get("parameters")
    if not isinstance(params, Mapping) or "inertia" not in params:
        raise InputError("'parameters' must be an object holding at least 'inertia'", path=path)
    values = {}
    for name, entry in params.items():
        if not isinstance(entry, Mapping) or "value" not in entry:
            raise InputError(f"parameter {name!r} must be an object with a 'value'", path=path)
        values[name] = entry["value"]
    joint = joint_from_parameters(
        values,
        friction=document.get("friction", "viscous"),
        kind=document.get("joint", "rotary"),
        path=path,
    )
    controller = rate = sensor = None
    if document.get("controller"):
        controller = controller_from_spec(document["controller"], path=path)
        rate = document["controller"].get("sample_rate")
        if rate is not None:
            rate = _check_value("sample_rate", rate, path)
            if not 0 < rate <= MAX_SAMPLE_RATE:
                raise InputError(
                    f"controller sample_rate {rate:g} Hz must be > 0 and at most "
                    f"{MAX_SAMPLE_RATE:g}",
                    path=path,
                )
    if document.get("sensor"):
        s = document["sensor"]
        if not isinstance(s, Mapping):
            raise InputError(f"'sensor' must be an object, got {s!r}", path=path)
        values = {n: _check_value(n, s.get(n, 0.0), path) for n in ("resolution", "noise_std")}
        for name, value in values.items():
            if value < 0:
                raise InputError(f"sensor {name!r}: value {value} must be >= 0", path=path)
        sensor = Sensor(values["resolution"], values["noise_std"])
    return Model(joint, controller, rate, sensor, document)


def _report_schema():
    """What the report reads of a MODEL.json beyond `parse_model`: the fit's account."""
    from ._schema import ANY, Boolean, Columns, ListOf, MapOf, Maybe, Number, Obj, String

    number = Maybe(Number())  # null: a figure the fit could not estimate (jsonable)
    stats = Obj({k: Number() for k in ("mean", "std", "q05", "q95")}, ("mean", "std", "q05", "q95"))
    parameter = Obj(
        {
            "value": Number(),
            "std": number,
            "unit": String(),
            "fixed": Boolean(),
            "ci95": ListOf(number),
            "posterior": stats,
        },
        ("value",),
    )
    metrics = Obj(
        {k: number for k in ("fit_percent", "rmse", "relative_error_percent")}
        | {"ljung_box": Obj({"p_value": number})}
    )
    trial = Obj(
        {
            "name": String(),
            "kind": String(),
            "samples": Number(0, integer=True),
            "metrics": metrics,
            "trace": Columns(("time", "measured", "predicted")),
        },
        ("name",),
    )
    band = Columns(("time", "q05", "q50", "q95"), {"draws": Number(0, integer=True)})
    # What the report's chain paragraph prints (the chain's own diagnostics, always written by
    # identify --mcmc): required, so that a mutated or hand-edited account is one line.
    chain = {
        "walkers": Number(2, integer=True),
        "steps": Number(0, integer=True),
        "burn_in": Number(0, integer=True),
        "thin": Number(1, integer=True),
        "samples": Number(0, integer=True),
        "acceptance_fraction": Number(0, 1),
        "steps_per_autocorrelation_time": Number(0),
        "likelihood": Obj({"noise": String()}, ("noise",)),
    }
    mcmc = Obj(
        {
            "warnings": ListOf(String()),
            "predictive": MapOf(band),
            "autocorrelation_time": MapOf(number),
            "effective_sample_size": MapOf(number),
            "priors": MapOf(Obj({"distribution": String()})),
            "samples_file": String(file_name=True),
            **chain,
        },
        tuple(chain),
    )
    return Obj(
        {
            "joint": String(),
            "friction": String(),
            "parameters": MapOf(parameter),
            "free": ListOf(String()),
            "correlation": ListOf(ListOf(number)),
            "trials": ListOf(trial),
            "validation": ListOf(trial),
            "warnings": ListOf(String()),
            "notes": ListOf(String()),
            "mcmc": mcmc,
            "adequacy": Obj({"verdict": String()}),
            "frequency_response": MapOf(Obj({"measured": ANY})),
            "optimiser": MapOf(ANY),
            "criteria": MapOf(
                Obj(
                    {"aic": Number(), "bic": Number(), "parameters": Number(0, integer=True)},
                    ("aic", "bic", "parameters"),  # the report's selection table shows all three
                )
            ),
        },
        ("parameters",),
    )


def check_report_document(document: Mapping[str, Any], *, path=None) -> Mapping[str, Any]:
    """`parse_model`'s checks and the schema of everything else the report reads (its fit,
    trials, metrics, MCMC account); `InputError` naming the file and the field."""
    from ._schema import check

    parse_model(document, path=path)
    return check(document, _report_schema(), path=path)


def load_model(path: str | Path) -> Model:
    """Read and validate a model file; `InputError` names the file and what is wrong."""
    return parse_model(read_json(path, "model"), path=Path(path))


def model_document(
    joint: Joint,
    *,
    controller: C.AbstractController | None = None,
    sample_rate: float | None = None,
    names=None,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """A model document for a joint (the parameters in `names`, or all non-default ones)."""
    if names is None:
        default = joint_parameters(Joint())
        names = [n for n, v in joint_parameters(joint).items() if v != default[n]] or ["inertia"]
    values = joint_parameters(joint, names)
    doc: dict[str, Any] = {
        "version": VERSION,
        "joint": joint.kind,
        "friction": joint.friction,
        "parameters": {
            n: {"value": v, "unit": parameter_unit(n, joint.kind) if n != "delay" else "1"}
            for n, v in values.items()
        },
    }
    if controller is not None:
        doc["controller"] = controller_spec(controller)
        if sample_rate is not None:
            doc["controller"]["sample_rate"] = float(sample_rate)
    doc.update(extra or {})
    return doc

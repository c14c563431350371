"""`diffsim report MODEL.json [--gains GAINS.json] -o report.html`: one self-contained page."""

from __future__ import annotations

import argparse

HELP = "write a self-contained HTML report of an identified model (and its tuned gains)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", metavar="MODEL.json", help="from diffsim identify")
    parser.add_argument("--gains", metavar="GAINS.json", help="from diffsim tune: a gains section")
    parser.add_argument("-o", "--output", required=True, metavar="report.html")
    parser.add_argument("--force", action="store_true", help="replace an existing output")


def _samples(model_path, document: dict):
    """The posterior `.npz` named in MODEL.json's "mcmc" key, beside it; None if absent."""
    from pathlib import Path

    import numpy as np

    from .._errors import InputError

    name = document.get("mcmc", {}).get("samples_file")
    if not name:
        return None
    path = Path(model_path).with_name(name)
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except (OSError, ValueError) as e:
        raise InputError(f"not a readable samples file ({e})", path=path) from None


def _gains(path, document: dict):
    from identify._report import gains_section

    from .._files import read_json

    gains = _check_gains(read_json(path, "gains"), path)
    values = {n: e.get("value") for n, e in document["parameters"].items()}
    kp = gains.get("gains", {}).get("kp", {}).get("value")
    kd = gains.get("gains", {}).get("kd", {}).get("value", 0.0)
    rate = gains.get("sample_rate")
    regions = None
    if kp is not None and rate and values.get("inertia") and values.get("damping") is not None:

        def regions():
            import tune

            return tune.regions_figure(
                values["inertia"],
                values["damping"],
                1.0 / rate,
                kp=kp,
                kd=kd,
                joint=document.get("joint", "rotary"),
            )

    return gains_section(gains, regions, joint=document.get("joint", "rotary"))


def _check_gains(gains: dict, path) -> dict:
    """Each gain an object with a finite number "value" (what the report prints and plots)."""
    import math

    from .._errors import InputError

    section = gains.get("gains", {})
    if not isinstance(section, dict):
        raise InputError(f"'gains' must be an object, got {section!r}", path=path)
    for name, entry in section.items():
        value = entry.get("value") if isinstance(entry, dict) else None
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InputError(f"gain {name!r} must be an object with a number 'value'", path=path)
        if not math.isfinite(value):
            raise InputError(f"gain {name!r}: value {value} is not finite", path=path)
    return gains


def run(args: argparse.Namespace) -> int:
    from .._errors import InputError
    from .._files import atomic_open, check_writable, read_json

    check_writable(args.output, force=args.force)
    document = read_json(args.model, "model")
    if not isinstance(document.get("parameters"), dict) or not document["parameters"]:
        raise InputError("'parameters' must be a non-empty object", path=args.model)
    from .._model import parse_model

    parse_model(document, path=args.model)  # the same checks as every other reader's
    from identify._report import model_report

    gains = _gains(args.gains, document) if args.gains else None
    html = model_report(document, samples=_samples(args.model, document), gains=gains)
    with atomic_open(args.output, "w", force=args.force) as f:
        f.write(html)
    print(f"wrote {args.output}")
    return 0

"""`diffsim passivity`: are these gains passive and stable on this joint, and how far from the edge."""

from __future__ import annotations

import argparse

HELP = "passivity and coupled-stability limits and margins of PD gains (with a region plot)"
COMPILES = True  # runs JAX programs: the persistent compilation cache (diffsim/_cli/_cache.py)
MAX_DELAY_SAMPLES = 1000


def floats(text: str) -> list[float]:
    """'100,1000,10000' -> [100.0, 1000.0, 10000.0] (argparse type)."""
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a comma-separated list of numbers"
        ) from None
    if not values or any(not v >= 0 for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: give one or more numbers >= 0")
    return values


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", metavar="MODEL.json")
    parser.add_argument("--rate", type=float, help="controller rate [Hz] (default: the model's)")
    parser.add_argument("--kp", type=float, help="stiffness gain [N m/rad] (default: model's)")
    parser.add_argument("--kd", type=float, help="damping gain [N m s/rad] (default: model's, 0)")
    parser.add_argument("--delay", type=float, default=0.0, help="extra input delay [s]")
    parser.add_argument(
        "--human-stiffness",
        type=floats,
        default=[100.0, 1000.0, 10000.0],
        metavar="K1,K2,...",
        help="human stiffnesses [N m/rad, or N/m on a prismatic joint] (default 100,1000,10000)",
    )
    parser.add_argument(
        "--human-damping", type=float, default=0.0, help="human damping [N m s/rad] (default 0)"
    )
    parser.add_argument(
        "--quantisation", type=float, help="encoder step Delta [rad]: K_p <= 2 f_c / Delta"
    )
    parser.add_argument("-o", "--output", metavar="regions.png", help="plot the regions here")
    parser.add_argument("--force", action="store_true", help="replace an existing plot")
    parser.add_argument("--json", action="store_true", help="print the answer as JSON")


def _gains(args, model):
    """--kp/--kd, else the model's PD gains (inner PD of a feed-forward or admittance)."""
    kp, kd = args.kp, args.kd
    if (kp is None or kd is None) and model.controller is not None:
        from tune import controller_gains

        try:
            _, gains = controller_gains(model.controller)
        except ValueError:
            gains = {}
        kp = gains.get("kp") if kp is None else kp
        kd = gains.get("kd") if kd is None else kd
    return kp, 0.0 if kd is None else kd


def run(args: argparse.Namespace) -> int:
    import json
    import math

    import jax

    jax.config.update("jax_enable_x64", True)
    from diffsim._errors import InputError
    from diffsim._files import OUT_OF_RANGE, atomic_open, check_finite, check_writable
    from diffsim.documents.model import load_model

    model = load_model(args.model)
    from diffsim._cli._rate import controller_rate

    rate = controller_rate(model, args.rate, args.model)
    for name in ("kp", "kd", "delay", "human_damping", "quantisation"):
        value = getattr(args, name)
        if value is not None and not math.isfinite(value):
            raise InputError(f"--{name.replace('_', '-')} {value} is not finite")
    if args.quantisation is not None and not args.quantisation > 0:
        raise InputError(f"--quantisation {args.quantisation} must be an encoder step > 0")
    if args.output:
        check_writable(args.output, force=args.force)
    kp, kd = _gains(args, model)
    if args.delay * rate > MAX_DELAY_SAMPLES:  # the loop's polynomial has a root per sample
        raise InputError(
            f"--delay {args.delay} s is {args.delay * rate:.6g} samples at {rate:g} Hz; the "
            f"stability check takes at most {MAX_DELAY_SAMPLES}"
        )
    from tune._check import check_gains

    answer = check_gains(
        model.joint,
        1.0 / rate,
        kp=kp,
        kd=kd,
        delay=args.delay,
        human_stiffness=args.human_stiffness,
        human_damping=args.human_damping,
        quantisation=args.quantisation,
    )
    # NaN margins would print as "nan" and read as "stable: NO"; say why instead.
    check_finite(answer, "the answer", path=args.model, hint=OUT_OF_RANGE)
    if args.output:
        from tune import regions_figure

        figure = regions_figure(
            answer["inertia"],
            answer["damping"],
            1.0 / rate,
            kp=kp,
            kd=kd,
            human_stiffness=args.human_stiffness,
            human_damping=args.human_damping,
            delay_samples=answer["delay_samples"],
            joint=model.joint.kind,
        )
        with atomic_open(args.output, "wb", force=args.force) as f:
            figure.savefig(f, format="png", dpi=120)
    if args.json:
        from diffsim._files import jsonable

        print(json.dumps(jsonable(answer), indent=2))
    else:
        _print(answer, model.joint.kind)
    return 0


def _print(a: dict, joint: str) -> None:
    from diffsim._units import impedance_units

    u = impedance_units(joint)

    def verdict(x):
        return "n/a (no --kp)" if x is None else ("yes" if x else "NO")

    print(
        f"joint ({joint}): inertia {a['inertia']:.6g} {u.inertia}, damping b "
        f"{a['damping']:.6g} {u.damping}; T = {a['sample_period'] * 1e3:.6g} ms, delay "
        f"{a['delay_samples']} sample(s)"
    )
    if a["kp"] is not None:
        print(f"gains: K_p = {a['kp']:.6g} {u.stiffness}, K_d = {a['kd']:.6g} {u.damping}")
    print(f"passive: {verdict(a['passive'])}   stable: {verdict(a['stable'])}")
    limit = a["kp_limit_passive"]
    print(f"passive K_p limit at K_d = {a['kd']:.6g}: {limit:.6g} {u.stiffness}")
    if limit < 0:
        # Colgate's condition b > K_p (T/2 + T_d) + |K_d| solved for K_p: below zero when
        # |K_d| alone exceeds the damping b the sampled loop may spend.
        print(
            f"  (negative: no stiffness is passive at this K_d. The virtual damping |K_d| = "
            f"{abs(a['kd']):.6g} exceeds the joint's own damping b = {a['damping']:.6g} "
            f"{u.damping}, which is all a sampled-data loop may spend before it can return "
            f"more energy than it takes; passive gains need |K_d| < b, then K_p <= "
            f"(b - |K_d|) / (T/2 + T_d).)"
        )
    if a.get("passivity_margin") is not None:
        print(
            f"passivity margin b - K_p (T/2 + T_d) - |K_d|: {a['passivity_margin']:.6g} {u.damping}"
        )
    for kh, limit in a["kp_limit_stable"].items():
        line = (
            f"K_h = {kh} {u.stiffness}: stable K_p limit {limit:.6g} {u.stiffness}"
            if limit
            else f"K_h = {kh} {u.stiffness}:"
        )
        m = a["margins"].get(kh)
        if m:
            gm = m["gain_margin_db"]
            pm = m["phase_margin_deg"]
            line += (
                f"; |z|max {m['spectral_radius']:.6f}, gain margin "
                f"{'inf' if gm is None else f'{gm:.3g} dB'}, phase margin "
                f"{'n/a' if pm is None else f'{pm:.3g} deg'}"
            )
        print(line)

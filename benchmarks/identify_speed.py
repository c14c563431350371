"""How fast and how well does `identify` fit a Stribeck joint, against scipy and mujoco.sysid?

    python benchmarks/identify_speed.py                 # 20 s chirp + 6 s swing (minutes)
    python benchmarks/identify_speed.py --quick         # 3 s + 2 s, ~noise-free, 1 substep (~1 min)
    python benchmarks/identify_speed.py --json rows.json --seed 3 --substeps 10

The data are what `diffsim simulate` makes (`diffsim._synthetic.synthetic_recording`): a torque
chirp (0.1 to 10 Hz, 1 N m, horizontal: no gravity) and a free swing released at 1.5 rad
(gravity 2 N m), of one Stribeck joint (inertia 0.07 kg m^2, damping 0.4 N m s/rad, coulomb
0.3 N m, static 0.5 N m, stribeck_velocity 0.05 rad/s), measured by a 16384-count encoder
with 1e-4 rad Gaussian noise, 1 kHz, 10 substeps (the acceptance case of the identify issue).

Every engine starts from the same guess, every parameter `--start-factor` (2) times its truth
(offset and gravity_angle, true 0, start at 0), on the same trials, in one process:

- diffsim: `identify.identify(..., friction="stribeck")`, its equation-error initialiser
  replaced by that start (`identify(..., start=...)`), so the
  Levenberg-Marquardt output-error fit (multiple shooting, 0.5 s segments) starts 2x off.
  First call = compile included; second call = compile excluded. A third call from its own
  equation-error start, and the CLI end to end in a fresh process (`diffsim identify a.mcap
  b.mcap --friction stribeck`, equation-error start, compile and imports included; with its
  persistent compilation cache off, then cold (empty: it compiles and fills it) and warm (a
  second run loads the compiled programs)), are reported beside it.
- scipy and mujoco.sysid: see `_identify_reference` (what each fits, how MuJoCo's parameters
  map to diffsim's). `--scipy-shooting` adds scipy on diffsim's own multiple-shooting problem
  (sparse finite differences; slow). mujoco.sysid needs mujoco's extras
  (`pip install 'mujoco[sysid]'`: colorama, plotly, pyyaml, tabulate, imageio).

"replay RMSE": every trial simulated whole (single shooting) from the engine's initial states
with its estimates, in the numpy loop (diffsim, scipy) or MuJoCo (sysid), against the measured
position, over all samples. "vs diffsim": the engine's wall time over diffsim's (compile
included / excluded), from the same start.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)  # identification runs in float64 (as the CLI does)

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _identify_reference as ref  # noqa: E402

import diffsim  # noqa: E402
import identify  # noqa: E402
from diffsim._synthetic import synthetic_recording  # noqa: E402
from diffsim.documents.model import Model  # noqa: E402
from identify import trial_data  # noqa: E402
from identify._cli import single_threaded_blas  # noqa: E402
from identify.lsq import _output_error  # noqa: E402

TRUTH = dict(
    inertia=0.07, damping=0.4, coulomb=0.3, static=0.5, stribeck_velocity=0.05, offset=0.0,
    gravity=2.0, gravity_angle=0.0,
)  # fmt: skip
COLUMNS = ("inertia", "damping", "coulomb", "static", "stribeck_velocity", "gravity", "offset",
           "gravity_angle")  # fmt: skip
FULL = dict(chirp=20.0, swing=6.0, noise=1e-4, counts=16384)
# Quick: nearly noise-free (1e-6 rad keeps the noise-scale estimate meaningful: on exactly
# noise-free data identify's stopping rule, scaled by the misfit, ends the fit early), and one
# substep, so the finite-difference competitors finish in seconds.
QUICK = dict(chirp=3.0, swing=2.0, noise=1e-6, counts=0, substeps=1)
FULL = dict(FULL, substeps=10)


def recording(*, chirp, swing, noise, counts, seed, substeps) -> diffsim.Recording:
    """The chirp (horizontal) and the free swing (gravity), as `diffsim simulate` makes them."""
    sensor = (
        diffsim.Sensor.encoder(counts, noise_std=noise) if counts else diffsim.Sensor(0.0, noise)
    )

    def model(gravity):
        values = {k: v for k, v in TRUTH.items() if k != "gravity"}
        joint = diffsim.Joint(**values, gravity=gravity, friction="stribeck")
        return Model(joint, None, 1000.0, sensor, {})

    options = {"duration": chirp, "f1": 10.0}
    a = synthetic_recording(
        model(0.0), ["chirp"], seed=2 * seed, substeps=substeps, options=options
    )
    b = synthetic_recording(
        model(TRUTH["gravity"]), ["free_swing"], seed=2 * seed + 1, substeps=substeps,
        options={"duration": swing, "initial_position": 1.5},
    )  # fmt: skip
    return diffsim.Recording(a.trials + b.trials, {"source": "benchmarks/identify_speed.py"})


CPU: list[float] = []  # process CPU time of each timed call [s]: steadier than wall on a shared CPU


def start_values(factor: float) -> dict[str, float]:
    return {n: factor * v for n, v in TRUTH.items()}


def run_diffsim(trials, start, substeps) -> tuple[identify.IdentifyResult, float, list[float]]:
    """`identify` from `start` (None: its own equation-error start); wall time and the
    time of each Levenberg-Marquardt iteration since the call began. The call's process CPU
    time (all threads) goes to `CPU[-1]`."""
    stamps: list[float] = []
    cpu = time.process_time()
    began = time.perf_counter()
    listener = lambda *_: stamps.append(time.perf_counter() - began)  # noqa: E731
    with _output_error.listening(listener):
        result = identify.identify(
            trials, friction="stribeck", start=start, options=identify.FitOptions(substeps=substeps)
        )
    wall = time.perf_counter() - began
    CPU.append(time.process_time() - cpu)
    return result, wall, stamps


def run_cli(rec: diffsim.Recording, directory: Path) -> tuple[float, float, float]:
    """`diffsim identify` end to end in fresh processes (imports, compile, fit, write) [s]:
    with the compilation cache off, then twice on an empty cache of its own (cold: compiles
    and fills it; warm: loads the compiled programs)."""
    import os

    from diffsim._mcap import write_recording

    paths = []
    for trial in rec.trials:
        paths.append(directory / f"{trial.name}.mcap")
        write_recording(paths[-1], diffsim.Recording((trial,), rec.metadata))
    command = [sys.executable, "-m", "diffsim", "identify", *map(str, paths), "--friction",
               "stribeck", "-o", str(directory / "model.json"), "--force"]  # fmt: skip
    seconds = []
    for cache in ("0", str(directory / "cache"), str(directory / "cache")):
        began = time.perf_counter()
        env = dict(os.environ, DIFFSIM_COMPILATION_CACHE=cache)
        subprocess.run(command, check=True, capture_output=True, env=env)
        seconds.append(time.perf_counter() - began)
    return tuple(seconds)


def _diffsim_row(name, result, first, second, stamps, data, substeps, start) -> dict:
    """`stamps`: the timed call's Levenberg-Marquardt iterations (every solve of the call:
    identify may restart its solve, and its `optimiser.iterations` counts only the last)."""
    values = result.values
    initial = [(r["initial_position"], r["initial_velocity"]) for r in result.chosen.trials]
    return {
        "engine": name,
        "start": start,
        "fitted": list(result.chosen.names) + ["each 0.5 s segment's initial state"],
        "wall_incl": first,
        "wall_excl": second,
        "iterations": len(stamps),
        "evaluations": len(stamps),  # each LM iteration: one forward-mode linearisation
        "last_solve_iterations": int(result.chosen.optimiser["iterations"]),
        "restarts": len(result.chosen.optimiser.get("restarts", ())),
        "status": result.chosen.optimiser["status"],
        "values": dict(values),
        "errors": ref.relative_errors(values, TRUTH),
        "rmse": ref.replay_rmse(values, data, substeps, initial),
    }


def _engine_row(name, fit: ref.EngineFit, rmse: float) -> dict:
    return {
        "engine": name,
        "start": "2x",
        "fitted": list(fit.fitted),
        "wall_incl": fit.wall_time,
        "wall_excl": fit.wall_time,
        "iterations": fit.iterations,
        "evaluations": fit.evaluations,
        "status": fit.status,
        "values": dict(fit.values),
        "errors": ref.relative_errors(fit.values, TRUTH),
        "rmse": rmse,
    }


def table(rows: list[dict]) -> str:
    base = next(r for r in rows if r["engine"] == "diffsim")
    head = ["engine", "start", "wall incl. compile [s]", "wall excl. [s]", "vs diffsim (incl./excl.)",
            "CPU incl./excl. [s]",
            "iterations", "simulations"] + [f"{c} err" for c in COLUMNS] + ["replay RMSE [rad]"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        ratio = (
            f"{r['wall_incl'] / base['wall_incl']:.1f}x / {r['wall_excl'] / base['wall_excl']:.1f}x"
            if r["wall_excl"] is not None
            else f"{r['wall_incl'] / base['wall_incl']:.1f}x / -"
        )
        errors = [_error(r["errors"].get(c), c) for c in COLUMNS]
        excl = "" if r["wall_excl"] is None else f"{r['wall_excl']:.2f}"
        cpu = "/".join(f"{r[k]:.2f}" for k in ("cpu_incl", "cpu_excl") if r.get(k) is not None)
        cells = [r["engine"], r["start"], f"{r['wall_incl']:.2f}", excl, ratio, cpu,
                 str(r.get("iterations", "")), str(r.get("evaluations", "")), *errors,
                 "" if r.get("rmse") is None else f"{r['rmse']:.3g}"]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _error(e, name) -> str:
    if e is None:
        return "n/a"
    return f"{e:.2g}" if name in ("offset", "gravity_angle") else f"{100 * e:.2g} %"


def parse(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--quick", action="store_true", help="3 s chirp + 2 s swing, no noise or encoder"
    )
    p.add_argument("--chirp", type=float, help="chirp duration [s] (20; quick 3)")
    p.add_argument("--swing", type=float, help="free-swing duration [s] (6; quick 2)")
    p.add_argument("--noise", type=float, help="position noise std [rad] (1e-4; quick 0)")
    p.add_argument(
        "--counts", type=int, help="encoder counts per revolution, 0: none (16384; quick 0)"
    )
    p.add_argument("--seed", type=int, default=0, help="sensor noise seed")
    p.add_argument("--substeps", type=int, help="plant substeps per 1 ms tick (10; quick 1)")
    p.add_argument("--start-factor", type=float, default=2.0, help="start = factor x truth")
    p.add_argument("--skip", action="append", default=[], choices=["scipy", "mujoco", "cli", "ee"],
                   help="leave an engine out (repeatable)")  # fmt: skip
    p.add_argument(
        "--scipy-shooting", action="store_true",
        help="also scipy on diffsim's multiple-shooting problem (sparse differences; slow)",
    )  # fmt: skip
    p.add_argument("--scipy-max-nfev", type=int, help="cap scipy's residual evaluations")
    p.add_argument(
        "--scipy-tol", type=float, default=1e-8, help="scipy's ftol and xtol (its default)"
    )
    p.add_argument("--json", type=Path, help="write the rows here")
    return p.parse_args(argv)


def main(argv=None) -> list[dict]:
    args = parse(argv)
    # As the CLI runs (diffsim identify): OpenBLAS on one thread; scipy's loop shares it.
    single_threaded_blas()
    case = dict(QUICK if args.quick else FULL)
    for k in case:
        if getattr(args, k) is not None:
            case[k] = getattr(args, k)
    args.substeps = case.pop("substeps")
    rec = recording(**case, seed=args.seed, substeps=args.substeps)
    data = [trial_data(t) for t in rec.trials]
    start = start_values(args.start_factor)
    label = f"{args.start_factor:g}x"
    print(
        f"case: {case}, seed {args.seed}, substeps {args.substeps}, start {label} truth", flush=True
    )
    rows = []

    first, t1, stamps = run_diffsim(rec.trials, start, args.substeps)
    second, t2, stamps2 = run_diffsim(rec.trials, start, args.substeps)
    rows.append(_diffsim_row("diffsim", second, t1, t2, stamps2, data, args.substeps, label))
    rows[-1]["first_iteration_at"] = stamps[0] if stamps else None  # compile, roughly
    rows[-1]["cpu_incl"], rows[-1]["cpu_excl"] = CPU[-2], CPU[-1]
    print(f"diffsim: {t1:.2f} s first call, {t2:.2f} s second (CPU {CPU[-2]:.2f} s, "
          f"{CPU[-1]:.2f} s); first LM iteration {stamps[0]:.2f} s into the first call, "
          f"{len(stamps)} iterations", flush=True)  # fmt: skip
    if "ee" not in args.skip:
        own, t3, stamps3 = run_diffsim(rec.trials, None, args.substeps)
        rows.append(
            _diffsim_row("diffsim", own, None, t3, stamps3, data, args.substeps, "equation error")
        )
        rows[-1]["wall_incl"] = t3
        rows[-1]["wall_excl"] = None
        rows[-1]["cpu_incl"] = CPU[-1]
    if "cli" not in args.skip and args.substeps == 10:
        with tempfile.TemporaryDirectory() as directory:
            off, cold, warm = run_cli(rec, Path(directory))
        for label, seconds in (("no cache", off), ("cold cache", cold), ("warm cache", warm)):
            rows.append({"engine": f"diffsim CLI (fresh process, {label})",
                         "start": "equation error", "fitted": rows[0]["fitted"],
                         "wall_incl": seconds, "wall_excl": None, "errors": {}, "rmse": None})  # fmt: skip
        print(f"diffsim identify CLI end to end: {off:.2f} s without the compilation cache, "
              f"{cold:.2f} s filling it, {warm:.2f} s from it", flush=True)  # fmt: skip
    if "scipy" not in args.skip:
        cpu = time.process_time()
        fit = ref.fit_scipy(
            data, start, substeps=args.substeps, max_nfev=args.scipy_max_nfev,
            ftol=args.scipy_tol, xtol=args.scipy_tol,
        )  # fmt: skip
        cpu = time.process_time() - cpu
        rows.append(_engine_row("scipy least_squares (numpy loop)", fit,
                                ref.replay_rmse(fit.values, data, args.substeps, fit.initial)))  # fmt: skip
        rows[-1]["cpu_incl"] = rows[-1]["cpu_excl"] = cpu
        print(f"scipy: {fit.wall_time:.2f} s (CPU {cpu:.2f} s), {fit.status}", flush=True)
    if args.scipy_shooting:
        fit = ref.fit_scipy_shooting(
            data, start, substeps=args.substeps, max_nfev=args.scipy_max_nfev,
            ftol=args.scipy_tol, xtol=args.scipy_tol,
        )  # fmt: skip
        rows.append(_engine_row("scipy least_squares, multiple shooting", fit,
                                ref.replay_rmse(fit.values, data, args.substeps, fit.initial)))  # fmt: skip
        print(f"scipy (multiple shooting): {fit.wall_time:.2f} s, {fit.status}", flush=True)
    if "mujoco" not in args.skip:
        fit, _ = ref.fit_mujoco(data, start, substeps=args.substeps)
        rows.append(_engine_row("mujoco.sysid (MJCF hinge)", fit,
                                ref.mujoco_rmse(data, fit.values, args.substeps)))  # fmt: skip
        print(f"mujoco.sysid: {fit.wall_time:.2f} s", flush=True)
    truth_initial = [ref.initial_state(t.position, t.sample_period) for t in data]
    rows.append({"engine": "truth", "start": "-", "fitted": [], "wall_incl": float("nan"),
                 "wall_excl": None, "errors": {}, "values": dict(TRUTH),
                 "rmse": ref.replay_rmse(TRUTH, data, args.substeps, truth_initial)})  # fmt: skip
    print()
    print(table(rows))
    if args.json:
        args.json.write_text(json.dumps({"case": case, "seed": args.seed,
                                         "substeps": args.substeps, "rows": rows}, indent=1))  # fmt: skip
    return rows


if __name__ == "__main__":
    main()

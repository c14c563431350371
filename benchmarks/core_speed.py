"""Steps per second of `diffsim.simulate` beside a plain numpy loop and MuJoCo MJX.

The trial: a 20 s, 1 kHz torque chirp (0.1 to 20 Hz, 1 N m) into a horizontal Stribeck joint held
by a PD controller (kp 20 N m/rad, kd 0.5 N m s/rad), for batches of parameter sets spread
+-50 % about inertia 0.05 kg m^2, damping 0.1 N m s/rad, coulomb 0.3 N m, static 0.45 N m,
stribeck_velocity 0.05 rad/s. The same controller rate, substeps and step size in all three:

- diffsim: `jax.jit(jax.vmap(lambda j: diffsim.simulate(j, controller, inputs, substeps=S)))`
  over a Joint whose varied leaves have shape [batch]; returns the whole Trajectory. The
  Joint has `terms=()`: no gravity, cogging or stops, as in the numpy loop and the MJX model.
- diffsim-cost: the same through `diffsim.simulate_cost` with the tracking cost
  sum (position - reference)^2: nothing stored per tick (the large-batch and tuning form).
- numpy (`_numpy_reference`): at batch 1 a plain Python loop on floats; above, the same loop on
  numpy arrays of shape [batch] (vectorised over the batch, Python over time).
- mjx (`_mjx_reference`): `jax.vmap` of a `lax.scan` over ticks of `mjx.step` on a one-hinge
  MJCF model (armature = inertia, damping, frictionloss = coulomb).

"steps" = plant substeps x batch. Each JAX engine is called once to compile, then timed three
times (best kept, `block_until_ready`); compile = first call minus best. Where a whole trial
would take too long (numpy and MJX at large batches) or its trajectory would not fit the memory
cap (diffsim at large batches), the first `ticks` ticks of the same chirp are timed and the time
scaled linearly to 20 s; the table says so. Prints a markdown table headed by the command.

    python benchmarks/core_speed.py                 # CPU: batches 1,100,10000, substeps 1,10
    python benchmarks/core_speed.py --quick         # a small version, seconds
    python benchmarks/core_speed.py --batches 1000,100000,1000000 --dtype float32   # a GPU
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

BASE = dict(inertia=0.05, damping=0.1, coulomb=0.3, static=0.45, stribeck_velocity=0.05)
KP, KD = 20.0, 0.5
RATE = 1000.0
ENGINES = ("diffsim", "diffsim-cost", "numpy", "mjx")


@dataclass(frozen=True)
class Result:
    engine: str
    batch: int
    substeps: int
    ticks: int  # ticks timed
    best: float  # best of the timed runs [s]
    compile: float | None  # first call minus best [s]
    trial_ticks: int

    @property
    def steps_per_second(self) -> float:
        return self.batch * self.substeps * self.ticks / self.best

    @property
    def trial_seconds(self) -> float:
        """Time for the whole trial, scaled linearly from the ticks timed."""
        return self.best * self.trial_ticks / self.ticks


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ints = lambda s: tuple(int(x) for x in s.split(","))
    p.add_argument("--batches", type=ints, default=None, help="default 1,100,10000")
    p.add_argument("--substeps", type=ints, default=None, help="default 1,10")
    p.add_argument("--engines", type=lambda s: tuple(s.split(",")), default=ENGINES)
    p.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    p.add_argument("--duration", type=float, default=None, help="trial length [s], default 20")
    p.add_argument("--repeats", type=int, default=3, help="timed runs; the best is kept")
    p.add_argument(
        "--max-output-gb",
        type=float,
        default=None,
        help="cap on a diffsim Trajectory's size; longer trials are timed shorter and scaled "
        "(default 1 on CPU, 8 on an accelerator)",
    )
    p.add_argument(
        "--mjx-budget",
        type=float,
        default=None,
        help="MJX steps (batch x substeps x ticks) per timed run (default 2e5 CPU, 1e8 GPU)",
    )
    p.add_argument(
        "--jax-budget",
        type=float,
        default=None,
        help="diffsim steps per timed run (default 2e8 on CPU, 1e12 on an accelerator)",
    )
    p.add_argument("--numpy-budget", type=float, default=2e7, help="numpy element-steps a run")
    p.add_argument("--quick", action="store_true", help="batches 1,100, substeps 1, a 2 s trial")
    args = p.parse_args(argv)
    # --quick changes the defaults only; options given explicitly win.
    defaults = ((1, 100), (1,), 2.0) if args.quick else ((1, 100, 10_000), (1, 10), 20.0)
    for name, value in zip(("batches", "substeps", "duration"), defaults, strict=True):
        if getattr(args, name) is None:
            setattr(args, name, value)
    unknown = set(args.engines) - set(ENGINES)
    if unknown:
        p.error(f"unknown engines {sorted(unknown)}; choose from {ENGINES}")
    return args


def parameter_sets(batch: int, seed: int = 0) -> dict[str, np.ndarray]:
    """`batch` joints, each parameter uniform in [0.5, 1.5] x its BASE value."""
    rng = np.random.default_rng(seed)
    sets = {k: v * rng.uniform(0.5, 1.5, batch) for k, v in BASE.items()}
    sets["static"] = np.maximum(sets["static"], sets["coulomb"])  # breakaway >= sliding
    return sets


def chirp_torque(duration: float) -> np.ndarray:
    from diffsim import torque_chirp

    return np.asarray(torque_chirp(duration=duration, rate=RATE, amplitude=1.0).torque)


def horizon(ticks_wanted: int, cap: float) -> int:
    """The ticks to time: all of them if under `cap`, else a round number below it."""
    if ticks_wanted <= cap:
        return ticks_wanted
    ticks = max(int(cap), 2)
    scale = 10 ** max(int(math.log10(ticks)) - 1, 0)
    return ticks // scale * scale


def time_jax(fn, arg, repeats: int) -> tuple[float, float]:
    """(best, compile) [s] of a jitted function: first call minus the best of `repeats`."""
    import jax

    start = time.perf_counter()
    jax.block_until_ready(fn(arg))
    first = time.perf_counter() - start
    best = min(_timed(lambda: jax.block_until_ready(fn(arg))) for _ in range(repeats))
    return best, first - best


def _timed(call) -> float:
    start = time.perf_counter()
    call()
    return time.perf_counter() - start


def run_diffsim(batch, substeps, torque, args, *, cost=False) -> tuple[int, float, float]:
    import jax
    import jax.numpy as jnp

    import diffsim

    cap = args.jax_budget / (batch * substeps)
    if not cost:  # Trajectory: time, position, velocity, measured, command, [batch, time] each
        cap = min(cap, args.max_output_gb * 1e9 / (5 * np.dtype(args.dtype).itemsize * batch))
    ticks = horizon(len(torque), cap)
    inputs = diffsim.trial_inputs(1 / RATE, torque=jnp.asarray(torque[:ticks], args.dtype))
    params = {k: jnp.asarray(v, args.dtype) for k, v in parameter_sets(batch).items()}
    # The numpy loop's model: a horizontal joint without cogging or stops, so neither engine
    # pays for the two sines and the stop test a substep that the model does not have.
    joints = diffsim.replace(diffsim.Joint(friction="stribeck", terms=()), **params)
    joints = jax.tree.map(lambda x: x.astype(args.dtype), joints)
    # Only the varied leaves carry the batch axis; the rest stay scalars shared by all.
    axes = jax.tree.map(lambda x: 0 if jnp.ndim(x) else None, joints)
    controller = diffsim.controllers.PD(
        kp=jnp.asarray(KP, args.dtype), kd=jnp.asarray(KD, args.dtype)
    )
    if cost:
        tracking = lambda tick: jnp.square(tick.position - tick.reference)
        sim = lambda j: diffsim.simulate_cost(j, controller, inputs, tracking, substeps=substeps)
    else:
        sim = lambda j: diffsim.simulate(j, controller, inputs, substeps=substeps)
    best, compile_ = time_jax(jax.jit(jax.vmap(sim, in_axes=(axes,))), joints, args.repeats)
    return ticks, best, compile_


def run_numpy(batch, substeps, torque, args) -> tuple[int, float, None]:
    import _numpy_reference

    params = parameter_sets(batch)
    if batch == 1:
        params = {k: float(v[0]) for k, v in params.items()}  # the plain Python loop
        cap = 2e5 / substeps  # Python floats: about 1.5 us a substep
    else:
        params = {k: v.astype(args.dtype) for k, v in params.items()}
        cap = min(2e4, args.numpy_budget / batch) / substeps
    ticks = horizon(len(torque), cap)
    run = lambda: _numpy_reference.simulate(
        params, KP, KD, torque[:ticks], sample_period=1 / RATE, substeps=substeps
    )
    return ticks, min(_timed(run) for _ in range(args.repeats)), None


def run_mjx(batch, substeps, torque, args) -> tuple[int, float, float]:
    import _mjx_reference
    import jax
    import jax.numpy as jnp

    ticks = horizon(len(torque), min(2e4, args.mjx_budget / batch) / substeps)
    model = _mjx_reference.model(
        **{k: BASE[k] for k in _mjx_reference.PARAMETERS}, timestep=1 / RATE / substeps
    )
    sets = parameter_sets(batch)
    params = {k: jnp.asarray(sets[k], args.dtype) for k in _mjx_reference.PARAMETERS}
    u = jnp.asarray(torque[:ticks], args.dtype)
    sim = lambda p: _mjx_reference.simulate(
        model, p, KP, KD, u, sample_period=1 / RATE, substeps=substeps
    )
    best, compile_ = time_jax(jax.jit(jax.vmap(sim)), params, args.repeats)
    return ticks, best, compile_


RUNNERS = {
    "diffsim": run_diffsim,
    "diffsim-cost": lambda *a: run_diffsim(*a, cost=True),
    "numpy": run_numpy,
    "mjx": run_mjx,
}


def measure(args) -> list[Result]:
    torque = chirp_torque(args.duration)
    results = []
    for substeps in args.substeps:
        for batch in args.batches:
            for engine in args.engines:
                ticks, best, compile_ = RUNNERS[engine](batch, substeps, torque, args)
                results.append(Result(engine, batch, substeps, ticks, best, compile_, len(torque)))
                print(f"# {_row(results[-1], results)}", file=sys.stderr, flush=True)
    return results


def _ratio(ours: str, r: Result, results: list[Result]) -> str:
    match = [x for x in results if (x.engine, x.batch, x.substeps) == (ours, r.batch, r.substeps)]
    return f"{match[0].steps_per_second / r.steps_per_second:.1f}x" if match else ""


def _row(r: Result, results: list[Result]) -> str:
    timed = f"{r.ticks / RATE:g}" + ("" if r.ticks == r.trial_ticks else " (scaled)")
    compile_ = "" if r.compile is None else f"{r.compile:.2f}"
    return (
        f"| {r.engine} | {r.batch} | {r.substeps} | {timed} | {r.best:.4g} | "
        f"{r.trial_seconds:.4g} | {compile_} | {r.steps_per_second:.3g} | "
        f"{_ratio('diffsim', r, results)} | {_ratio('diffsim-cost', r, results)} |"
    )


def table(results: list[Result], args, command: str) -> str:
    import jax

    device = jax.devices()[0]
    lines = [
        f"`{command}`",
        "",
        f"{device.platform} ({device.device_kind}), {len(jax.devices())} device(s), "
        f"{args.dtype}, trial {args.duration:g} s at {RATE:g} Hz, best of {args.repeats}, "
        f"diffsim at {_revision()}",
        "",
        "| engine | batch | substeps | timed [s of trial] | best run [s] | trial [s] "
        "| compile [s] | steps/s | diffsim / this | diffsim-cost / this |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    lines += [_row(r, results) for r in results]
    lines += ["", *targets(results)]
    return "\n".join(lines)


def targets(results: list[Result]) -> list[str]:
    """The issue's targets: >= 30x numpy at batch 1, >= 10x MJX at batch 10 000."""
    out = []
    by = {(r.engine, r.batch, r.substeps): r for r in results}
    for engine, batch, goal in (("numpy", 1, 30.0), ("mjx", 10_000, 10.0)):
        for ours in ("diffsim", "diffsim-cost"):
            for substeps in sorted({r.substeps for r in results}):
                mine, theirs = by.get((ours, batch, substeps)), by.get((engine, batch, substeps))
                if mine and theirs:
                    ratio = mine.steps_per_second / theirs.steps_per_second
                    verdict = "met" if ratio >= goal else "NOT met"
                    out.append(
                        f"- {ours} vs {engine} at batch {batch}, substeps {substeps}: "
                        f"{ratio:.1f}x (target {goal:g}x: {verdict})"
                    )
    return out


def _revision() -> str:
    """The commit diffsim was imported from, marked dirty if diffsim/ has local changes."""
    import subprocess

    import diffsim

    root = Path(diffsim.__file__).resolve().parents[1]
    git = lambda *a: subprocess.run(
        ["git", "-C", str(root), *a], capture_output=True, text=True
    ).stdout.strip()
    commit = git("rev-parse", "--short", "HEAD") or "unknown commit"
    return commit + (" + local changes" if git("status", "--porcelain", "diffsim") else "")


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", args.dtype == "float64")
    on_cpu = jax.default_backend() == "cpu"
    if args.max_output_gb is None:
        args.max_output_gb = 1.0 if on_cpu else 8.0
    if args.jax_budget is None:
        args.jax_budget = 2e8 if on_cpu else 1e12
    if args.mjx_budget is None:
        args.mjx_budget = 2e5 if on_cpu else 1e8
    command = shlex.join(["python", "benchmarks/core_speed.py", *argv])
    print(table(measure(args), args, command))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""From which walker batch on the GPU wins at `identify --mcmc`: log-posterior evaluations/s.

The log-posterior of `recordings/emps.mcap` with Coulomb friction, built as
`diffsim identify recordings/emps.mcap --friction coulomb --mcmc` builds it, through the
library (least squares, then `identify.bayes._start.prepare` with the fit's standard
deviations and covariances), evaluated for batches of walkers through the function emcee calls
(`identify.bayes._mcmc.sharded_log_prob`: one jitted `vmap` over the batch, float64). A chain
of W walkers evaluates W / 2 of them a call, so batch B is the call of a 2 B-walker chain. The
walkers are the chain's own start (drawn about the optimum), repeated to fill a batch.

Each batch: compile (the first call minus the best), then the best of `--repeats` calls;
evaluations/s = batch / best. Run once per platform, the second run naming the first's file:

    JAX_PLATFORMS=cuda python benchmarks/mcmc_gpu.py --batches 16,256,4096,65536 --json gpu.json
    JAX_PLATFORMS=cpu python benchmarks/mcmc_gpu.py --batches 16,256,4096,65536 \\
        --json cpu.json --against gpu.json

prints the ratio table (this run against the other, per batch). `--unroll 1,8` times the
likelihood's simulations with `diffsim.simulate(..., unroll=N)` for each N in turn (ticks, and
their substeps, fused per loop iteration: on a GPU, fewer and larger kernels for the
recording's sequential ticks), the log-posterior checked against the first N's to 1e-9
relative at the smallest batch.
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import diffsim  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ints = lambda s: tuple(int(x) for x in s.split(","))
    p.add_argument("--recording", default=str(ROOT / "recordings" / "emps.mcap"))
    p.add_argument("--friction", default="coulomb")
    p.add_argument("--batches", type=ints, default=(16, 256, 4096, 65536))
    p.add_argument("--repeats", type=int, default=3, help="timed calls a batch; the best kept")
    p.add_argument(
        "--unroll", type=ints, default=(1,), help="ticks a loop iteration (simulate), a list"
    )
    p.add_argument("--json", default=None, help="write the rows here")
    p.add_argument("--against", default=None, help="another run's --json: print the ratios")
    return p.parse_args(argv)


def start_of(recording: str, friction: str):
    """The chain's start as `diffsim identify RECORDING --friction F --mcmc` prepares it."""
    import identify
    from diffsim._mcap import read_recording
    from identify.bayes._start import prepare

    trials = read_recording(recording).trials
    fit = identify.identify(trials, friction=friction).chosen
    covariances = None
    if fit.covariance_robust is not None:  # as `identify.bayes.sample_posterior`
        covariances = (np.asarray(fit.covariance), np.asarray(fit.covariance_robust))
    return prepare(
        fit.problem,
        trial_names=tuple(t["name"] for t in fit.trials),
        std=fit.std,
        covariances=covariances,
    )


def _host():
    """The CPU device, if this process has the CPU backend."""
    try:
        return jax.devices("cpu")[0]
    except RuntimeError:
        return None


def use_unroll(unroll: int, original=diffsim.simulate) -> None:
    """Make every `diffsim.simulate` call of this process fuse `unroll` ticks an iteration,
    and drop the compiled programs so that the next calls trace it anew."""
    diffsim.simulate = functools.partial(original, unroll=unroll)
    jax.clear_caches()


def time_batch(posterior, walkers: np.ndarray, batch: int, repeats: int) -> dict:
    from identify.bayes._mcmc import sharded_log_prob

    log_prob = sharded_log_prob(posterior, batch)
    thetas = np.resize(walkers, (batch, walkers.shape[1]))
    start = time.perf_counter()
    values = log_prob(thetas)
    first = time.perf_counter() - start
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        log_prob(thetas)  # returns numpy: the device has finished
        times.append(time.perf_counter() - start)
    best = min(times)
    finite = np.isfinite(values)
    return dict(
        batch=batch,
        best=best,
        compile=first - best,
        evaluations_per_s=batch / best,
        finite=int(finite.sum()),
        values=values[: len(walkers)].tolist(),
    )


def main(argv=None) -> int:
    args = parse_args(argv)
    device = jax.devices()[0]
    print(
        f"{device.platform} ({device.device_kind}), {len(jax.devices())} device(s), "
        f"jax {jax.__version__}",
        flush=True,
    )
    start = time.perf_counter()
    # The fit is no part of what is timed: on an accelerator it runs on the host's CPU (where
    # `diffsim identify` would run it), and the posterior's arrays follow the calls to it.
    # (JAX_PLATFORMS=cuda,cpu: with cuda alone there is no CPU backend, and it runs there.)
    with jax.default_device(_host() or device):
        begin = start_of(args.recording, args.friction)
    print(
        f"least squares and start: {time.perf_counter() - start:.1f} s; "
        f"{begin.initial.shape[1]} sampled dimensions",
        flush=True,
    )
    rows, reference = [], None
    document = dict(platform=device.platform, device=device.device_kind, rows=rows)
    for unroll in args.unroll:
        use_unroll(unroll)
        print(
            f"\nunroll {unroll}\n\n| batch | best call [s] | evaluations/s | compile [s] | finite |"
        )
        print("|---:|---:|---:|---:|---:|")
        for batch in args.batches:
            try:
                timed = time_batch(begin.posterior, begin.initial, batch, args.repeats)
            except Exception as error:  # out of device memory, most likely: say so, go on
                print(f"| {batch} | failed: {str(error).splitlines()[0][:120]} | | | |")
                continue
            row = dict(unroll=unroll, **timed)
            rows.append(row)
            if args.json:  # after every batch: a run stopped at its time limit keeps its rows
                Path(args.json).write_text(json.dumps(document, indent=1))
            print(
                f"| {batch} | {row['best']:.4g} | {row['evaluations_per_s']:.4g} | "
                f"{row['compile']:.1f} | {row['finite']}/{batch} |",
                flush=True,
            )
        mine = [r for r in rows if r["unroll"] == unroll]
        if not mine:
            continue
        values = np.asarray(mine[0]["values"])
        if reference is None:
            reference = (unroll, values)
        else:
            gap = np.max(np.abs(values - reference[1]) / np.abs(reference[1]))
            same = "same" if gap <= 1e-9 else "DIFFERENT"
            print(
                f"unroll {unroll} against unroll {reference[0]}: max relative difference "
                f"{gap:.2e} of the log-posterior ({same} to 1e-9)"
            )
    if args.against:
        print_ratios(document, json.loads(Path(args.against).read_text()))
    return 0


def print_ratios(ours: dict, theirs: dict) -> None:
    """Evaluations/s of the other run (its best unroll at each batch) over this one's."""
    print(
        f"\n| batch | unroll here / there | {ours['platform']} ({ours['device']}) [eval/s] | "
        f"{theirs['platform']} ({theirs['device']}) [eval/s] | "
        f"{theirs['platform']} / {ours['platform']} |"
    )
    print("|---:|---:|---:|---:|---:|")
    for r in ours["rows"]:
        there = [x for x in theirs["rows"] if x["batch"] == r["batch"]]
        o = max(there, key=lambda x: x["evaluations_per_s"], default=None)
        if o is not None:
            print(
                f"| {r['batch']} | {r['unroll']} / {o['unroll']} | {r['evaluations_per_s']:.4g} | "
                f"{o['evaluations_per_s']:.4g} | "
                f"{o['evaluations_per_s'] / r['evaluations_per_s']:.2f}x |"
            )


if __name__ == "__main__":
    sys.exit(main())

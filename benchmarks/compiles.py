"""Count what one `diffsim` command compiles: XLA programs per name, tracing and compile seconds.

    python benchmarks/compiles.py [--top N] [--json FILE] -- identify CHIRP --friction stribeck ...

Runs the command in this process (this checkout's `diffsim`, the CLI's own compilation-cache
setup, so DIFFSIM_COMPILATION_CACHE=0 gives a cold run) and listens to JAX's own monitoring
events: every backend compile (a program XLA built, or took from the persistent cache: those
are counted apart), every jaxpr trace and lowering, with the function's name. Prints the
totals, the process's CPU seconds (user + sys, the figure to compare on a shared machine) and
the names that compiled most. Compiles of one name more than once are the duplicates to share.
"""

from __future__ import annotations

import argparse
import collections
import json
import resource
import sys
import time

import jax.monitoring

EVENTS = {
    "/jax/core/compile/backend_compile_duration": "compile",
    "/jax/core/compile/jaxpr_trace_duration": "trace",
    "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
}
counts: dict[str, collections.Counter] = {k: collections.Counter() for k in EVENTS.values()}
seconds: dict[str, collections.Counter] = {k: collections.Counter() for k in EVENTS.values()}
hits = collections.Counter()


def _duration(event: str, duration: float, **kwargs) -> None:
    kind = EVENTS.get(event)
    if kind is not None:
        name = str(kwargs.get("fun_name", "?"))
        counts[kind][name] += 1
        seconds[kind][name] += duration


def _event(event: str, **kwargs) -> None:
    if event.startswith("/jax/compilation_cache/cache_"):
        hits[event.rsplit("/", 1)[1]] += 1


jax.monitoring.register_event_duration_secs_listener(_duration)
jax.monitoring.register_event_listener(_event)


def cpu() -> float:
    used = resource.getrusage(resource.RUSAGE_SELF)
    return used.ru_utime + used.ru_stime


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--top", type=int, default=25)
    parser.add_argument("--json", help="write the counts here")
    parser.add_argument("argv", nargs=argparse.REMAINDER, help="-- then the diffsim command")
    args = parser.parse_args()
    argv = args.argv[1:] if args.argv[:1] == ["--"] else args.argv
    start, start_cpu = time.perf_counter(), cpu()
    from diffsim._cli import main as diffsim_main

    code = diffsim_main(argv)
    wall, used = time.perf_counter() - start, cpu() - start_cpu
    total = {k: sum(v.values()) for k, v in counts.items()}
    spent = {k: sum(v.values()) for k, v in seconds.items()}
    print(
        f"diffsim {' '.join(argv[:1])}: exit {code}, wall {wall:.1f} s, CPU {used:.1f} s; "
        f"compiles {total['compile']} ({spent['compile']:.1f} s), traces {total['trace']} "
        f"({spent['trace']:.1f} s), lowerings {total['lower']} ({spent['lower']:.1f} s); "
        f"persistent cache {dict(hits)}",
        file=sys.stderr,
    )
    for name, n in seconds["compile"].most_common(args.top):
        print(f"  {counts['compile'][name]:4d} x {n:7.2f} s  {name}", file=sys.stderr)
    if args.json:
        with open(args.json, "w") as out:
            json.dump(
                {
                    "wall": wall,
                    "cpu": used,
                    "exit": code,
                    "hits": dict(hits),
                    **{k: dict(v) for k, v in counts.items()},
                    **{f"{k}_seconds": dict(v) for k, v in seconds.items()},
                },
                out,
                indent=1,
            )
    return code


if __name__ == "__main__":
    sys.exit(main())

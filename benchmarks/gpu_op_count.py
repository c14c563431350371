"""The located reversal's arithmetic beside the plain proximal step's, counted in the program
XLA compiles (on whatever backend runs it; the CPU when no GPU is at hand):

    python benchmarks/gpu_op_count.py [--variant located,previous,plain] [--batch 1000]

For `gpu.py`'s loop (float32, substeps 10, no unrolling, so that one substep is the body of
the inner `while`), the HLO operations that the substep loop's body runs per joint-step, by
kind, after XLA's optimisations (loop-invariant code hoisted out, fusions formed): divisions
and transcendentals cost several issue slots each on a GPU, the rest about one.
"""

from __future__ import annotations

import argparse
import collections
import re
import sys
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parent))
import gpu  # noqa: E402
import gpu_variants  # noqa: E402

# Bookkeeping, no arithmetic per element.
UNCOUNTED = {
    "parameter",
    "constant",
    "broadcast",
    "bitcast",
    "tuple",
    "get-tuple-element",
    "copy",
    "fusion",
    "call",
    "while",
    "reshape",
    "dynamic-slice",
    "dynamic-update-slice",
}
HEAVY = {"divide", "exponential", "sine", "cosine", "log", "power", "sqrt", "rsqrt"}


def computations(text: str) -> dict[str, str]:
    """HLO computation name -> its text (from its header line to its closing brace)."""
    found, name = {}, None
    for line in text.split("\n"):
        header = re.match(r"(?:ENTRY )?%([\w.\-]+) \(", line)
        if header:
            name, found[header.group(1)] = header.group(1), line
        elif name is not None:
            found[name] += "\n" + line
            if line == "}":
                name = None
    return found


def ops_of(name: str, comps: dict[str, str]) -> collections.Counter:
    """Elementwise operations of a computation, through the fusions and calls it makes."""
    counts = collections.Counter()
    for line in comps[name].split("\n")[1:]:
        m = re.match(r"\s+(?:ROOT )?%\S+ = .*?\s([a-z][a-z\-]*)\(", line)
        if not m:
            continue
        for callee in re.findall(r"(?:calls|to_apply)=%([\w.\-]+)", line):
            counts += ops_of(callee, comps)
        if m.group(1) not in UNCOUNTED:
            counts[m.group(1)] += 1
    return counts


def substep_body(text: str) -> str:
    """The innermost while loop's body: the one that calls no other while."""
    comps = computations(text)
    bodies = re.findall(r"while\(.*?body=%([\w.\-]+)", text)
    inner = [b for b in bodies if " while(" not in comps[b]]
    if len(set(inner)) != 1:
        raise SystemExit(f"expected one innermost while body, found {sorted(set(inner))}")
    return inner[0]


def count(variant: str, batch: int) -> collections.Counter:
    gpu_variants.use(variant)
    run, joints = gpu.diffsim_runner(batch, 0.1, 10, 1, jnp.float32)
    text = run.lower(joints).compile().as_text()
    return ops_of(substep_body(text), computations(text))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--variant", default=",".join(gpu_variants.VARIANTS))
    p.add_argument("--batch", type=int, default=1000)
    args = p.parse_args(argv)
    device = jax.devices()[0]
    print(f"{device.platform} ({device.device_kind}), jax {jax.__version__}, batch {args.batch}")
    rows = {v: count(v, args.batch) for v in args.variant.split(",")}
    kinds = sorted(set().union(*rows.values()))
    print("| variant | all | heavy (divide, exp, ...) | " + " | ".join(kinds) + " |")
    print("|---|---:|---:|" + "---:|" * len(kinds))
    for v, c in rows.items():
        heavy = sum(n for k, n in c.items() if k in HEAVY)
        print(
            f"| {v} | {sum(c.values())} | {heavy} | " + " | ".join(str(c[k]) for k in kinds) + " |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The output-error fit's Levenberg-Marquardt loop, optimistix against the hand-written one,
interleaved in one process on the same compiled linearisation: CPU time per iteration.

    PYTHONPATH=$PWD [taskset -c 0] python benchmarks/lm_loop_ab.py [--repeats 6]

The hand-written loop is the one optimistix replaced, read from git (4b0db2c's
identify/_levenberg_marquardt.py: a `lax.while_loop` with the same step, acceptance, damping
and stopping rules). Both solve `identify_speed.py`'s 20 s chirp + 6 s swing (Stribeck, 10
substeps) from identify's equation-error start; a warm call's process CPU over its
iterations, calls alternating in order, and the compiled programs' flops and bytes (XLA's
cost analysis), which say whether the loops differ in work or only in bookkeeping.
"""

import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import equinox as eqx  # noqa: E402
import identify_speed as bench  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import identify  # noqa: E402
import identify._identify as _identify  # noqa: E402
from identify._cli import single_threaded_blas  # noqa: E402
from identify.lsq import _output_error, _shooting  # noqa: E402

BEFORE = "4b0db2c"  # the parent of the architecture wave: the hand-written loop


def handwritten():
    source = subprocess.run(
        ["git", "-C", str(ROOT), "show", f"{BEFORE}:identify/_levenberg_marquardt.py"],
        check=True, capture_output=True, text=True,
    ).stdout  # fmt: skip
    path = Path(tempfile.mkdtemp()) / "handwritten_lm.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location("handwritten_lm", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # equinox's dataclasses look their module up
    spec.loader.exec_module(module)
    return module.levenberg_marquardt


def problem():
    """identify's first output-error solve (x0, param, problems, layout), caught before it runs."""
    caught = {}

    class Caught(Exception):
        pass

    def catch(x, param, problems, layout, **options):
        caught.update(x=x, param=param, problems=tuple(problems), layout=layout, **options)
        raise Caught

    rec = bench.recording(**bench.FULL, seed=0)
    original, _identify.fit_output_error = _identify.fit_output_error, catch
    try:
        identify.identify(rec.trials, friction="stribeck", options=identify.FitOptions(substeps=10))
    except Caught:
        pass
    finally:
        _identify.fit_output_error = original
    return caught


def solver(lm):
    @eqx.filter_jit
    def solve(x0, param, problems, groups, layout, options):
        max_steps, xtol, ftol, count, max_move = options
        linearise = lambda x: _output_error._linearise(x, param, problems, groups, layout)  # noqa: E731
        bound = _output_error.step_bound(param, x0.shape[0], max_move)
        return lm(linearise, x0, residuals=count, max_steps=max_steps, xtol=xtol, ftol=ftol,
                  max_move=bound)  # fmt: skip

    return solve


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=6)
    repeats = parser.parse_args().repeats
    single_threaded_blas()
    c = problem()
    problems = c["problems"]
    options = _output_error._options(problems, 100, c["atol"], c["rtol"], None)  # identify's
    args = (jnp.asarray(c["x"], dtype=jnp.float64), c["param"], problems,
            _shooting.groups(problems), c["layout"], options)  # fmt: skip
    loops = {
        "optimistix": solver(_output_error.levenberg_marquardt),
        "hand-written": solver(handwritten()),
    }
    for name, solve in loops.items():
        compiled = solve.lower(*args).lowered.compile()
        cost = compiled.cost_analysis()
        cost = cost[0] if isinstance(cost, list) else cost
        r = solve(*args)
        print(f"{name}: {int(r.steps)} steps, cost {float(r.cost):.10g}; compiled: "
              f"{cost['flops']:.0f} flops, {cost['bytes accessed']:.0f} bytes", flush=True)  # fmt: skip
    per = {name: [] for name in loops}
    for k in range(repeats):
        for name in list(loops)[:: 1 if k % 2 == 0 else -1]:
            cpu = time.process_time()
            r = jax.block_until_ready(loops[name](*args))
            per[name].append(
                (time.process_time() - cpu) / (int(r.steps) + 1)
            )  # + y0's linearisation
    load = os.getloadavg()[0]
    for name, values in per.items():
        ms = ", ".join(f"{1e3 * v:.0f}" for v in values)
        print(
            f"{name}: {1e3 * np.median(values):.1f} ms CPU per iteration (median; {ms}); load {load:.1f}"
        )


if __name__ == "__main__":
    main()

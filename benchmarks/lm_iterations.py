"""CPU time per Levenberg-Marquardt iteration of identify, in any tree of this repository.

    git worktree add --detach /tmp/before COMMIT
    cd TREE && PYTHONPATH=$PWD taskset -c 0 python benchmarks/lm_iterations.py [TREE]

One fit of `benchmarks/identify_speed.py`'s data (20 s chirp + 6 s swing, Stribeck, 10
substeps) from identify's own equation-error start: a compiling call, then two warm ones.
Each iteration is stamped (wall, process CPU, step) through the solver's progress listener;
a call runs several solves (identify's start check, its fit, the washboard restarts, the
substep check at the end), each counting its steps from 0, so the time per iteration is taken
within solves only: the host work between them (covariances, jackknife, step bias) is
printed apart. `taskset -c 0` keeps XLA on one core: on the shared 2-core machine the CPU time
of a program whose two threads wait on each other grows with the load (see RESULTS.md,
"The optimistix loop"). TREE (default: this file's) must be the tree on PYTHONPATH.
"""

import inspect
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
tree = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).resolve().parents[1]).resolve()
sys.path.insert(0, str(tree / "benchmarks"))

import identify  # noqa: E402

if (tree / "identify" / "lsq").is_dir():
    from identify.lsq import _output_error
else:  # before identify/ was split by stage
    from identify import _output_error
assert str(_output_error.__file__).startswith(str(tree)), _output_error.__file__
try:
    from identify._cli import single_threaded_blas
except ImportError:
    from diffsim._cli.identify import single_threaded_blas
single_threaded_blas()
import identify_speed as bench  # noqa: E402

FULL = {k: v for k, v in bench.FULL.items() if k != "substeps"}
rec = bench.recording(**FULL, seed=0, substeps=10)


def call():
    stamps = []
    c0, w0 = time.process_time(), time.perf_counter()

    def listener(step, *_):
        stamps.append((time.perf_counter() - w0, time.process_time() - c0, step))

    with _output_error.listening(listener):
        if "options" in inspect.signature(identify.identify).parameters:
            options = identify.FitOptions(substeps=10)
            identify.identify(rec.trials, friction="stribeck", options=options)
        else:
            identify.identify(rec.trials, friction="stribeck", substeps=10)
    return stamps, (time.perf_counter() - w0, time.process_time() - c0)


for label in ("compiling", "warm", "warm"):
    stamps, (wall, cpu) = call()
    starts = [i for i, s in enumerate(stamps) if s[2] == 0]
    solves = [stamps[a:b] for a, b in zip(starts, starts[1:] + [len(stamps)], strict=True)]
    steps = sum(len(s) - 1 for s in solves)
    within = sum(s[-1][1] - s[0][1] for s in solves)
    between = sum(b[0][1] - a[-1][1] for a, b in zip(solves, solves[1:], strict=False))
    print(
        f"{tree.name} {label}: {len(solves)} solves of {[len(s) for s in solves]} stamps; "
        f"{1e3 * within / max(steps, 1):.0f} ms CPU per iteration within solves ({steps}); "
        f"{between:.2f} s CPU between solves; call {wall:.2f} s wall / {cpu:.2f} s CPU",
        flush=True,
    )

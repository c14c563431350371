"""`gpu.py --variant plain`: the integrator's step before c052391 (a whole step of Coulomb
friction against the end velocity, no located reversal), for a same-card baseline of what
locating reversals costs:

    python benchmarks/gpu_plain_proximal.py --batches 100000,1000000 --substeps 1,10 --unroll 8

The options are gpu.py's; `python benchmarks/gpu.py --variant located,plain ...` times both
in one process. Not a diffsim model: see `gpu_variants.py`.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

if __name__ == "__main__":
    import gpu

    sys.argv = ["gpu.py", *sys.argv[1:], "--variant", "plain"]
    raise SystemExit(gpu.main())

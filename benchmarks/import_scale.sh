#!/usr/bin/env bash
# A large CSV import and `inspect` of the result, before and after, in one run (issue 20):
# wall time, CPU time and peak RSS (/usr/bin/time -v) of each step, one process at a time.
#
#   benchmarks/import_scale.sh ROWS BEFORE_TREE [AFTER_TREE]
#
# BEFORE_TREE and AFTER_TREE are source trees (e.g. `git archive main | tar -x -C DIR`);
# AFTER_TREE defaults to this checkout. The log is (t, q) at 1 kHz, 9 significant digits.
set -euo pipefail
rows=${1:?rows}; before=${2:?before tree}; after=${3:-$(cd "$(dirname "$0")/.." && pwd)}
python=${PYTHON:-/work/main/.venv/bin/python}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$python" - "$rows" "$work/log.csv" <<'PY'
import sys
import numpy as np
rows, path = int(sys.argv[1]), sys.argv[2]
with open(path, "w") as f:
    f.write("t,q\n")
    for start in range(0, rows, 1_000_000):
        t = np.arange(start, min(rows, start + 1_000_000)) / 1000.0
        np.savetxt(f, np.c_[t, 0.5 * np.sin(t)], delimiter=",", fmt="%.9g")
PY
echo "$rows rows, $(du -h "$work/log.csv" | cut -f1) of CSV"
measure() {  # label tree command...
    local label=$1 tree=$2; shift 2
    (cd "$tree" && PYTHONPATH=$tree /usr/bin/time -v "$python" -m diffsim "$@") \
        >"$work/out" 2>"$work/err" || { echo "$label failed:"; tail -3 "$work/err"; return; }
    local wall user rss
    wall=$(grep "Elapsed (wall" "$work/err" | awk '{print $NF}')
    user=$(grep "User time" "$work/err" | awk '{print $NF}')
    rss=$(grep "Maximum resident" "$work/err" | awk '{print $NF}')
    # CPU (user) seconds besides the wall clock: on a shared machine the wall is its load's
    echo "$label: wall $wall, user ${user} s, peak RSS $((rss / 1024)) MB"
}
for side in before after; do
    tree=$before; [[ $side == after ]] && tree=$after
    measure "$side import " "$tree" import "$work/log.csv" -o "$work/$side.mcap" --kind chirp \
        --channel time=t --channel position=q --force
    measure "$side inspect" "$tree" inspect "$work/$side.mcap"
done
cmp -s "$work/before.mcap" "$work/after.mcap" && echo "the two recordings are the same bytes"

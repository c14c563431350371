#!/usr/bin/env bash
# Two source trees' identify_speed.py and mcmc_speed.py, interleaved in one run.
#
#   git worktree add --detach /tmp/before COMMIT
#   benchmarks/before_after.sh /tmp/before /tmp/after OUT [ROUNDS]
#
# Each tree runs its own copy of the two benchmarks (a module move changes a benchmark's
# imports, not what it times), with PYTHONPATH at that tree. The order alternates (before,
# after; then after, before; ...) so that the shared machine's load drifts over both alike.
# Every run's wall, user and system CPU time (children included: the CLI runs in fresh
# processes) come from /usr/bin/time, beside the load average when it started; the
# benchmarks' own output goes to OUT/NAME.ROUND.TREE.log and a summary line to OUT/times.tsv.
# PYTHON (default python) runs them; IDENTIFY_ARGS and MCMC_ARGS override the arguments.
# Caveat: with the project installed editable, a module a tree lacks is found in the
# installed tree instead (its package __path__ is extended by the editable finder): a tree's
# own benchmark imports only its own modules, but a script written for one tree may not.
set -euo pipefail
before=$(realpath "$1")
after=$(realpath "$2")
out=$(realpath -m "$3")
rounds=${4:-2}
python=${PYTHON:-python}
identify_args=${IDENTIFY_ARGS:---skip scipy --skip mujoco}
mcmc_args=${MCMC_ARGS:---steps 500 --numpy-steps 1 --skip-nuts --skip-report}
mkdir -p "$out"
printf 'benchmark\tround\ttree\tcommit\tload1\twall_s\tuser_s\tsys_s\trc\n' >"$out/times.tsv"

run() {  # benchmark round tree-label tree-path args...
    local name=$1 round=$2 label=$3 tree=$4
    shift 4
    local log="$out/$name.$round.$label.log" commit load rc=0
    commit=$(git -C "$tree" rev-parse --short HEAD)
    load=$(cut -d' ' -f1 /proc/loadavg)
    (cd "$tree" && PYTHONPATH="$tree" /usr/bin/time -f 'TIME %e %U %S' -o "$log.time" \
        "$python" "benchmarks/$name.py" "$@" >"$log" 2>&1) || rc=$?
    read -r _ wall user sys <"$log.time" || true
    printf '%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\n' "$name" "$round" "$label" "$commit" "$load" \
        "$wall" "$user" "$sys" "$rc" | tee -a "$out/times.tsv"
}

for round in $(seq 1 "$rounds"); do
    if ((round % 2)); then order=(before after); else order=(after before); fi
    for name in identify_speed mcmc_speed; do
        # shellcheck disable=SC2086 # the argument strings are word lists
        if [[ $name == identify_speed ]]; then args=($identify_args); else args=($mcmc_args); fi
        for label in "${order[@]}"; do
            if [[ $label == before ]]; then tree=$before; else tree=$after; fi
            run "$name" "$round" "$label" "$tree" "${args[@]}"
        done
    done
done

#!/usr/bin/env bash
# `identify --friction auto` against one `--friction stribeck` fit, cold (no compilation
# cache), CPU time (user + sys: the machine is shared, wall times are not comparable), for
# two source trees in one run, interleaved (before, after; then after, before...).
#
#   git worktree add --detach /tmp/trust-before main
#   benchmarks/auto_vs_stribeck.sh /tmp/trust-before "$PWD" OUT [ROUNDS]
#
# Cases: the shipped free swing (`--window 0.72:`) and a 10 s Stribeck chirp made by
# `diffsim simulate` (seed 1; inertia 0.07, damping 0.4, coulomb 0.3, static 0.5,
# stribeck_velocity 0.05). PYTHON (default python) runs each tree's own CLI, PYTHONPATH at it.
# FIRST (default 1) is the first round's number (an even one starts with the after tree).
# One line per run in OUT/times.tsv: case, friction, round, tree, commit, load, user, sys, wall.
set -euo pipefail
before=$(realpath "$1")
after=$(realpath "$2")
out=$(realpath -m "$3")
rounds=${4:-1}
python=${PYTHON:-python}
mkdir -p "$out"
cat >"$out/M.json" <<'J'
{"version": 1, "joint": "rotary", "friction": "stribeck",
 "parameters": {"inertia": {"value": 0.07}, "damping": {"value": 0.4},
                "coulomb": {"value": 0.3}, "static": {"value": 0.5},
                "stribeck_velocity": {"value": 0.05}}}
J
[[ -f $out/chirp.mcap ]] || (cd "$after" && PYTHONPATH="$after" "$python" -m diffsim simulate \
    --model "$out/M.json" --trial chirp --duration 10 --seed 1 -o "$out/chirp.mcap" >/dev/null)
printf 'case\tfriction\tround\ttree\tcommit\tload1\tuser_s\tsys_s\twall_s\trc\n' >"$out/times.tsv"

run() {  # case friction round label tree recording args...
    local case=$1 friction=$2 round=$3 label=$4 tree=$5 recording=$6
    shift 6
    local log="$out/$case.$friction.$round.$label" commit load rc=0
    commit=$(git -C "$tree" rev-parse --short HEAD)
    load=$(cut -d' ' -f1 /proc/loadavg)
    (cd "$tree" && DIFFSIM_COMPILATION_CACHE=0 PYTHONPATH="$tree" /usr/bin/time \
        -f '%U %S %e' -o "$log.time" "$python" -m diffsim identify "$recording" \
        --friction "$friction" "$@" -o "$log.json" --force >"$log.log" 2>&1) || rc=$?
    read -r user sys wall <"$log.time" || true
    printf '%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\n' "$case" "$friction" "$round" "$label" \
        "$commit" "$load" "$user" "$sys" "$wall" "$rc" | tee -a "$out/times.tsv"
}

for round in $(seq "${FIRST:-1}" "$rounds"); do
    if ((round % 2)); then order=(before after); else order=(after before); fi
    for case in swing chirp; do
        for friction in stribeck auto; do
            for label in "${order[@]}"; do
                if [[ $label == before ]]; then tree=$before; else tree=$after; fi
                if [[ $case == swing ]]; then
                    run swing "$friction" "$round" "$label" "$tree" \
                        "$tree/recordings/free_swing.mcap" --window 0.72:
                else
                    run chirp "$friction" "$round" "$label" "$tree" "$out/chirp.mcap"
                fi
            done
        done
    done
done

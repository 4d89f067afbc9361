#!/bin/sh
# Runs the benchmarks whose figures README.md and docs/fmu.md quote and keeps what each
# printed in bench/results/<name>.txt, headed by the command, the commit, the date and the
# machine's load just before it ran, so that every quoted timing has its output in the
# repository. Run it with the cores quiet (no DEM run beside it: pause one with SIGSTOP).
#
#     sh bench/record.sh [NAME ...]      NAME: core step fmu work_precision one_hour one_hour_case1
#                                        (default: all)
set -eu
cd "$(dirname "$0")/.."
mkdir -p bench/results

record() {
    name=$1; shift
    out=bench/results/$name.txt
    tmp=$(mktemp bench/results/.$name.XXXXXX)
    {
        echo "# command: $*"
        echo "# commit: $(git rev-parse --short HEAD)$(git diff --quiet HEAD -- fmu_src build_fmu.py bench examples || echo ' (with uncommitted changes)')"
        echo "# date: $(date -u +%Y-%m-%dT%H:%M:%SZ); $(nproc) cores; load average before: $(cut -d' ' -f1-3 /proc/loadavg) (1, 5, 15 min); running now: $(cut -d' ' -f4 /proc/loadavg | cut -d/ -f1)"
    } > "$tmp"
    # a failed benchmark leaves no results file behind, only its message
    if "$@" >> "$tmp" 2>&1; then mv "$tmp" "$out"; echo "wrote $out"; else cat "$tmp"; rm -f "$tmp"; exit 1; fi
}

names=${*:-core step fmu work_precision one_hour one_hour_case1}
for n in $names; do
    case $n in
        core) record bench_core python3 bench/bench_core.py ;;
        step) record bench_step python3 bench/bench_step.py ;;
        fmu) record bench_fmu taskset -c 1 python3 bench/bench_fmu.py --runs 5 ;;
        work_precision) record work_precision python3 bench/work_precision.py all ;;
        one_hour) record one_hour python3 examples/one_hour.py --png docs/one_hour.png ;;
        one_hour_case1) record one_hour_case1 python3 examples/one_hour.py --set ore_mode=1 ;;
        *) echo "unknown benchmark $n: expected core, step, fmu, work_precision, one_hour or one_hour_case1" >&2; exit 2 ;;
    esac
done

#!/usr/bin/env bash
# The paper campaign, a pair of task runs at a time (the two cores), each finished run exported
# at once as a bundle (workbench runs export) for the home that reports them all.
#   docs/results/paper/run-cells.sh HOME BUNDLES "TASK SEED METHOD METHOD" ...
# e.g. docs/results/paper/run-cells.sh ~/wb docs/results/paper/bundles "PickAndMove 0 herlase her"
# TASK is a workbench task without its prefix and -v0; a cell already bundled is skipped.
set -euo pipefail
home=$1 bundles=$2
shift 2
for pair in "$@"; do
    read -r task seed first second <<< "$pair"
    env="workbench/$task-v0"
    methods=()
    for method in $first $second; do
        [ -f "$bundles/$task-$method-seed$seed.tar.gz" ] || methods+=("$method")
    done
    [ ${#methods[@]} -gt 0 ] || continue
    list=$(IFS=,; echo "${methods[*]}")
    cell=("tasks=[$env]" "seeds=[$seed]" "experiments={}" report=false timing=null)
    workbench --home "$home" run-pipeline paper "${cell[@]}" "methods=[$list]" --jobs 2
    for method in "${methods[@]}"; do
        workbench --home "$home" runs export paper "$bundles/$task-$method-seed$seed.tar.gz" \
            "${cell[@]}" "methods=[$method]"
    done
done

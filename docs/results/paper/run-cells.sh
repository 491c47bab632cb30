#!/usr/bin/env bash
# The paper campaign, a cell at a time, each finished run evaluated from 200 seeded starts of
# each kind (the report's --by-start, logged with the run's metrics) and exported at once as a
# bundle (workbench runs export) that carries its evaluation to the home that reports them all.
#   docs/results/paper/run-cells.sh HOME BUNDLES [--set OVERRIDE ...] "TASK SEED METHOD [METHOD ...]" ...
# e.g. docs/results/paper/run-cells.sh ~/wb docs/results/paper/bundles "PickAndMove 0 herlase her"
# --set adds an override to every cell, such as a diagnosis's variant:
#   run-cells.sh ~/wb docs/results/paper/bundles/diagnosis \
#     --set 'variants.herlase-no-contact={method: herlase, set: [env_kwargs.contact=false]}' \
#     "StackAOnB 1 herlase-no-contact"
# or another skill set (a bundle is named by task, method and seed, so each set has a folder):
#   run-cells.sh ~/wb docs/results/paper/bundles/K2 --set 'skill_sets=[K2]' "PickAndMove 0 herlase"
# TASK is a workbench task without its prefix and -v0; a run already bundled is skipped. A cell
# runs its methods side by side (one job each); two queues of one-method cells on one home keep
# both cores busy when the runs' lengths differ.
set -euo pipefail
home=$1 bundles=$2
shift 2
overrides=()
while [ "${1:-}" = --set ]; do
    overrides+=("$2")
    shift 2
done
for line in "$@"; do
    read -r task seed cell_methods <<< "$line"
    env="workbench/$task-v0"
    methods=()
    for method in $cell_methods; do
        [ -f "$bundles/$task-$method-seed$seed.tar.gz" ] || methods+=("$method")
    done
    [ ${#methods[@]} -gt 0 ] || continue
    list=$(IFS=,; echo "${methods[*]}")
    cell=("tasks=[$env]" "seeds=[$seed]" "experiments={}" report=false timing=null ${overrides[@]+"${overrides[@]}"})
    workbench --home "$home" run-pipeline paper "${cell[@]}" "methods=[$list]" --jobs ${#methods[@]}
    workbench --home "$home" report paper "${cell[@]}" "methods=[$list]" --by-start 200 > /dev/null
    for method in "${methods[@]}"; do
        workbench --home "$home" runs export paper "$bundles/$task-$method-seed$seed.tar.gz" \
            "${cell[@]}" "methods=[$method]"
    done
done

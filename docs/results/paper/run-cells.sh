#!/usr/bin/env bash
# The paper campaign, a cell at a time, each finished run evaluated from 200 seeded starts of
# each kind (the report's --by-start, logged with the run's metrics) and exported at once as a
# bundle (workbench runs export) that carries its evaluation to the home that reports them all.
#   docs/results/paper/run-cells.sh HOME BUNDLES [--ray ADDRESS] [--set OVERRIDE ...] "TASK SEEDS METHOD [METHOD ...]" ...
# e.g. docs/results/paper/run-cells.sh ~/wb docs/results/paper/bundles "PickAndMove 0 herlase her"
# SEEDS is one seed or a comma list ("PickAndMove 5,6,7,8,9 herlase her-grip-policy"). --ray runs
# each cell's stages on that Ray cluster (docs/cluster.md) instead of one local job per run.
# --set adds an override to every cell, such as a diagnosis's variant:
#   run-cells.sh ~/wb docs/results/paper/bundles/diagnosis \
#     --set 'variants.herlase-no-contact={method: herlase, set: [env_kwargs.contact=false]}' \
#     "StackAOnB 1 herlase-no-contact"
# or another skill set (a bundle is named by task, method and seed, so each set has a folder):
#   run-cells.sh ~/wb docs/results/paper/bundles/K2 --set 'skill_sets=[K2]' "PickAndMove 0 herlase"
# TASK is a workbench task without its prefix and -v0; a run already bundled is skipped (a cell of
# several seeds trains the grid of its unbundled methods and seeds: import the bundled runs of that
# grid first, or they train again). A cell runs its runs side by side (one job each); two queues
# of one-method cells on one home keep both cores busy when the runs' lengths differ.
set -euo pipefail
home=$1 bundles=$2
shift 2
overrides=() executor=()
while [ "${1:-}" = --set ] || [ "${1:-}" = --ray ]; do
    if [ "$1" = --ray ]; then executor=(--ray "$2"); else overrides+=("$2"); fi
    shift 2
done
for line in "$@"; do
    read -r task cell_seeds cell_methods <<< "$line"
    env="workbench/$task-v0"
    methods=() seeds=() runs=0
    for method in $cell_methods; do
        for seed in ${cell_seeds//,/ }; do
            if [ ! -f "$bundles/$task-$method-seed$seed.tar.gz" ]; then
                [[ " ${methods[*]} " == *" $method "* ]] || methods+=("$method")
                [[ " ${seeds[*]} " == *" $seed "* ]] || seeds+=("$seed")
                runs=$((runs + 1))
            fi
        done
    done
    [ $runs -gt 0 ] || continue
    list=$(IFS=,; echo "${methods[*]}") seed_list=$(IFS=,; echo "${seeds[*]}")
    cell() { echo "tasks=[$env]"; echo "seeds=[$1]"; echo "experiments={}"; echo report=false; echo timing=null; }
    mapfile -t grid < <(cell "$seed_list")
    run_with=(--jobs "$runs")
    [ ${#executor[@]} -eq 0 ] || run_with=("${executor[@]}")
    workbench --home "$home" run-pipeline paper "${grid[@]}" ${overrides[@]+"${overrides[@]}"} \
        "methods=[$list]" "${run_with[@]}"
    workbench --home "$home" report paper "${grid[@]}" ${overrides[@]+"${overrides[@]}"} \
        "methods=[$list]" --by-start 200 > /dev/null
    for method in "${methods[@]}"; do
        for seed in "${seeds[@]}"; do
            bundle="$bundles/$task-$method-seed$seed.tar.gz"
            [ -f "$bundle" ] && continue
            mapfile -t one < <(cell "$seed")
            workbench --home "$home" runs export paper "$bundle" "${one[@]}" \
                ${overrides[@]+"${overrides[@]}"} "methods=[$method]"
        done
    done
done

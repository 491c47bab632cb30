"""Success by the goal's height above the object's table start, from `workbench evaluate ID
--episodes 200 --env-kwarg in_hand_probability=0 --episodes-csv FILE` (round nine):
    python docs/results/paper/diagnosis/goal_bands.py FILE ..."""

import sys

import pandas as pd

for path in sys.argv[1:]:
    t = pd.read_csv(path, index_col="episode")
    height = t.goal_z - t.object_start_z  # table starts: the object rests on the table
    band = pd.cut(height, [-0.01, 0.03, 0.06, 0.10, 0.14, 0.20])
    lifted_misses = t[t.lifted & ~t.solved]
    print(path)
    print(
        t.groupby(band, observed=True)
        .agg(
            n=("solved", "size"),
            solved=("solved", "mean"),
            solved_once=("solved_once", "mean"),
            lifted=("lifted", "mean"),
            above_at_end_m=("above_goal_at_end_m", "median"),
        )
        .round(3)
        .to_string()
    )
    print(
        f"lifted, not solved: {len(lifted_misses)}; their end above the goal (median) "
        f"{lifted_misses.above_goal_at_end_m.median():+.3f} m, last distance "
        f"{lifted_misses.last_to_goal_m.median():.3f} m"
    )

"""The two-stage pipeline as a process of its own, for the kill-and-resume test:
python -m tests.run_two_stage HOME TRACE EPOCHS PAUSE"""

import sys

from tests.engine_stages import two_stage_pipeline
from workbench.home import Home
from workbench.pipeline import run_pipeline

if __name__ == "__main__":
    home, trace_file, epochs, pause = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
    result = run_pipeline(
        two_stage_pipeline(trace_file, epochs, pause),
        home=Home.resolve(home),
        experiment="engine-test",
        config={"epochs": epochs},
    )
    sys.exit(0 if result.ok else 1)

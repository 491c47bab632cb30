"""The two-stage pipeline as a process of its own, for the kill-and-resume test:
python -m tests.run_two_stage HOME TRACE EPOCHS PAUSE [SIBLINGS [JOBS]]; SIBLINGS more fits of
the same data and length, each tracing to TRACE.sibN, queue behind the first (one job) or run
beside it (more)."""

import sys

from tests.engine_stages import FitConfig, fit_regressor, two_stage_pipeline
from workbench.home import Home
from workbench.pipeline import Stage, run_pipeline

if __name__ == "__main__":
    home, trace_file, epochs, pause = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
    siblings = int(sys.argv[5]) if len(sys.argv) > 5 else 0
    jobs = int(sys.argv[6]) if len(sys.argv) > 6 else 1
    stages = two_stage_pipeline(trace_file, epochs, pause) + [
        Stage(
            f"sibling{n}",
            fit_regressor,
            FitConfig(trace=f"{trace_file}.sib{n}", epochs=epochs, pause=pause),
            ("data",),
            kind="test.fit",
        )
        for n in range(siblings)
    ]
    result = run_pipeline(
        stages,
        home=Home.resolve(home),
        experiment="engine-test",
        config={"epochs": epochs},
        jobs=jobs,
    )
    sys.exit(0 if result.ok else 1)

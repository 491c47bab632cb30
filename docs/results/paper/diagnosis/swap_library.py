"""Round four's library swap: a home whose shipped-library stages hold the skill policies and
models of the library as it was at f553ae9 (the earlier runs'), under today's identities.

    git show f553ae9:pipelines/skills/paper.tar.gz > /tmp/lib_old.tgz
    mkdir /tmp/lib_old && tar xzf /tmp/lib_old.tgz -C /tmp/lib_old
    workbench --home H skills import paper
    python docs/results/paper/diagnosis/swap_library.py /tmp/lib_old H

Each pair is (the f553ae9 library's stage, the shipped library's stage of the same skill and
kind); only the trained files move, and the manifest lists them again.
"""

import shutil
import sys
from pathlib import Path

from workbench.pipeline.artifacts import relist_outputs

PAIRS = {  # f553ae9 identity -> today's identity
    "6903b9dc981faf9e": "8f672d1de60aa26e",  # transit/train
    "2216b29d59532461": "3cd1309fb7359c32",  # grasp/train
    "fc0acd58ae194d38": "e682a58c002accfa",  # transfer/train
    "09c6853ab016bea6": "255e222c4628d402",  # transit/fit
    "91f9d6ddb97f9254": "1ea9a711961de4de",  # grasp/fit
    "f36d7bce62424b58": "37a2bdd3534525cc",  # transfer/fit
}

old, home = Path(sys.argv[1]) / "stages", Path(sys.argv[2]) / "stages"
for before, today in PAIRS.items():
    for name in ("policy.pt", "skill_model.pt"):
        if (old / before / name).exists():
            shutil.copyfile(old / before / name, home / today / name)
    relist_outputs(home / today)

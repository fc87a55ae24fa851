"""Run the DQN recipe's training in this process, for the checkpoint tests' subprocesses.

    python tests/helpers/run_dqn.py [HOOK] key=value ...   HOOK: one of the three below

--kill-at-commit N: SIGKILL this process inside the N-th checkpoint write, after its files are
written and before the rename that makes it visible (the worst moment to die).
--kill-at-frame F / --sigterm-at-frame F: SIGKILL / SIGTERM it once the batch that reaches frame F
is collected (between two checkpoints, at the same point in every run).
"""

import os
import signal
import sys

from chapter_trl import checkpoint
from chapter_trl.algos.dqn import make_agent
from chapter_trl.config import load_config
from chapter_trl.loop import train

args = sys.argv[1:]
if args and args[0] in ("--kill-at-frame", "--sigterm-at-frame"):
    # send the signal once a collected batch reaches this frame, before it is stored: a point
    # between two checkpoints, the same in every run
    sig = signal.SIGKILL if args[0] == "--kill-at-frame" else signal.SIGTERM
    at_frame, args = int(args[1]), args[2:]
    from chapter_trl.collector import EnvCollector

    collect = EnvCollector.collect

    def signalling_collect(self):
        batch = collect(self)
        if self.frames >= at_frame > self.frames - batch.numel():
            os.kill(os.getpid(), sig)
        return batch

    EnvCollector.collect = signalling_collect
if args and args[0] == "--kill-at-commit":
    kill_at, args = int(args[1]), args[2:]
    commit, calls = checkpoint._commit, [0]

    def dying_commit(tmp, final):
        calls[0] += 1
        if calls[0] == kill_at:
            os.kill(os.getpid(), signal.SIGKILL)
        commit(tmp, final)

    checkpoint._commit = dying_commit

train(load_config("dqn", args), make_agent)

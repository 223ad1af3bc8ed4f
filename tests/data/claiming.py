"""A csm-pipeline command started together with others on one ``--out``, to see which of them claims it.

Usage: python claiming.py READY_FD GATE_FD HELD_FD RELEASE_FD <csm-pipeline arguments...>. Once everything is
imported it writes one byte to READY_FD and waits for the test to close the write end of GATE_FD (every
claimant is released at that one moment: a barrier). If it wins the directory's lock it writes one byte to
HELD_FD and keeps the lock until the test closes the write end of RELEASE_FD, so every other claimant meets
the directory held, whatever the machine's load.
"""

import os
import sys

import csm_pipeline.study.run  # noqa: F401  (imported before the barrier: the claim is the race, not imports)
import csm_pipeline.study.sweep  # noqa: F401
from csm_pipeline.cli import main
from csm_pipeline.io import run_store

READY_FD, GATE_FD, HELD_FD, RELEASE_FD = (int(fd) for fd in sys.argv[1:5])
_lock = run_store._lock


def lock_and_hold(directory, job):
    handle = _lock(directory, job)
    if handle is not None:
        os.write(HELD_FD, b"h")
        os.read(RELEASE_FD, 1)  # end of file once the test closes its end
    return handle


run_store._lock = lock_and_hold
os.write(READY_FD, b"r")
os.read(GATE_FD, 1)
sys.argv = ["csm-pipeline", *sys.argv[5:]]
main()

"""``csm-pipeline sweep`` whose jobs, all but the first, wait forever: the moment a test interrupts it is then
known exactly (one result saved, the other jobs running), whatever the machine's load.

Usage: python held_sweep.py FD SPEED CONTROLLER <csm-pipeline arguments...>; the job (SPEED, CONTROLLER) runs
and, once its result is saved, writes one byte to the inherited file descriptor FD; the others block until
their worker is stopped.
"""

import os
import sys
import threading

from csm_pipeline import sweep
from csm_pipeline.cli import main

SAVED_FD = int(sys.argv[1])
FREE = (float(sys.argv[2]), sys.argv[3])
_run_job = sweep._job


def held_job(argument):
    _, speed, name, _ = argument
    if (speed, name) != FREE:
        threading.Event().wait()  # until the worker process is stopped
    finished = _run_job(argument)
    os.write(SAVED_FD, b"s")
    return finished


sweep._job = held_job  # forked workers inherit it
sys.argv = ["csm-pipeline", *sys.argv[4:]]
main()

"""``csm-pipeline sweep`` whose jobs, all but the first, wait forever: the moment a test interrupts it is then
known exactly (one result saved, the other jobs running), whatever the machine's load.

Usage: python held_sweep.py FD SPEED CONTROLLER <csm-pipeline arguments...>; the job (SPEED, CONTROLLER) runs
and, once the sweep has saved its result, the sweep writes one byte to the inherited file descriptor FD; the
other jobs block until their worker is stopped.
"""

import os
import sys
import threading

from csm_pipeline.cli import main
from csm_pipeline.study import sweep

SAVED_FD = int(sys.argv[1])
FREE = (float(sys.argv[2]), sys.argv[3])
_run_job = sweep._job
_save = sweep._save


def held_job(context, argument):
    _, speed, _, name, _ = argument
    if (speed, name) != FREE:
        threading.Event().wait()  # until the worker process is stopped
    return _run_job(context, argument)


def saved(directory, speed, seed, name, record, log):
    _save(directory, speed, seed, name, record, log)
    os.write(SAVED_FD, b"s")


sweep._job = held_job  # forked workers inherit it
sweep._save = saved  # the sweep's own process saves each result
sys.argv = ["csm-pipeline", *sys.argv[4:]]
main()

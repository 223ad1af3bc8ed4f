"""``csm-pipeline sweep`` whose jobs, all but the first, wait forever: the moment a test interrupts it is then
known exactly (one result saved, the other jobs running), whatever the machine's load.

Usage: python held_sweep.py SPEED CONTROLLER <csm-pipeline arguments...>; the job (SPEED, CONTROLLER) runs, the
others block until their worker is stopped.
"""

import sys
import threading

from csm_pipeline import sweep
from csm_pipeline.cli import main

FREE = (float(sys.argv[1]), sys.argv[2])
_run_job = sweep._job


def held_job(argument):
    _, speed, name, _ = argument
    if (speed, name) != FREE:
        threading.Event().wait()  # until the worker process is stopped
    return _run_job(argument)


sweep._job = held_job  # forked workers inherit it
sys.argv = ["csm-pipeline", *sys.argv[3:]]
main()

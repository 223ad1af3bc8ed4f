"""``csm-pipeline run`` whose controllers' simulations wait forever once started: the moment a test interrupts
it is then known exactly (every worker inside a simulation, nothing written but the run's lock), whatever the
machine's load.

Usage: python held_run.py FD <csm-pipeline arguments...>; each job, in its worker process, writes one byte to
the inherited file descriptor FD and then blocks until its worker is stopped.
"""

import os
import sys
import threading

from csm_pipeline.cli import main
from csm_pipeline.study import run

STARTED_FD = int(sys.argv[1])


def held_job(context, argument):
    os.write(STARTED_FD, b"j")
    threading.Event().wait()  # until the worker process is stopped


run.controller_job = held_job  # the job the run submits; forked workers inherit it
sys.argv = ["csm-pipeline", *sys.argv[2:]]
main()

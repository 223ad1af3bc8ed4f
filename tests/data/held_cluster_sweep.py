"""``csm-pipeline sweep --scheduler ...`` whose job (SPEED, CONTROLLER, SEED) blocks the first time a worker runs
it: it writes that worker's pid to the FIFO and waits until the test kills the worker. Run again on another
worker (the scheduler's doing), it finds its marker file and runs. Every job that finishes appends
"SPEED CONTROLLER SEED" to the COMPLETED file.

Usage: python held_cluster_sweep.py FIFO MARKER COMPLETED SPEED CONTROLLER SEED <csm-pipeline arguments...>
(the job function is defined here, in ``__main__``, so Dask ships it to the workers by value).
"""

import os
import sys
import threading

from csm_pipeline.cli import main
from csm_pipeline.study import sweep

FIFO, MARKER, COMPLETED = sys.argv[1:4]
HELD = (float(sys.argv[4]), sys.argv[5], int(sys.argv[6]))
_run_job = sweep._job


def held_job(context, argument):
    _, speed, seed, name, _ = argument
    if (speed, name, seed) == HELD:
        try:
            marker = os.open(MARKER, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            pass  # the second run, on another worker
        else:
            os.close(marker)
            with open(FIFO, "w") as fifo:
                fifo.write(str(os.getpid()))
            threading.Event().wait()  # until this worker process is killed
    result = _run_job(context, argument)
    with open(COMPLETED, "a") as completed:
        completed.write(f"{speed!r} {name} {seed}\n")
    return result


sweep._job = held_job
sys.argv = ["csm-pipeline", *sys.argv[7:]]
main()

"""The commands' orchestration, each module importing only those listed before it: the requests, a run's
result and setup, the jobs and where they run (local workers, a Dask cluster), then ``run``, ``sweep`` and
``tune`` (with the gain and speed search and the Monte Carlo statistics)."""

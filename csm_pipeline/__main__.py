"""``python -m csm_pipeline``: the console script."""

from csm_pipeline.cli import main

main()

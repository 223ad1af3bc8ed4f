"""Stream a finished recording file to Rerun viewers, in a process of its own.

``python -P viewer_stream.py FILE URL [URL...]`` (this file, run by path so that only Rerun is imported),
started by :meth:`~csm_pipeline.recording.stream.Recording.close` once ``FILE`` is complete: a viewer that stops
reading blocks this process, never the command, which waits for it a bounded time
(:data:`~csm_pipeline.recording.stream.VIEWER_WAIT_S`) and then kills it. The file's own recording and
blueprint are sent under their own ids, so the viewer shows what the file holds.
"""

from __future__ import annotations

import sys
from pathlib import Path

import rerun as rr
from rerun.chunk import RrdReader


def stream_file(path: Path, urls: list[str]) -> None:
    entry = RrdReader(path).recordings()[0]
    stream = rr.RecordingStream(entry.application_id, recording_id=entry.recording_id)
    stream.set_sinks(*(rr.GrpcSink(url) for url in urls))
    stream.log_file_from_path(path)
    stream.flush()  # unbounded here: the command's wait for this process is the bound
    stream.disconnect()


if __name__ == "__main__":
    stream_file(Path(sys.argv[1]), sys.argv[2:])

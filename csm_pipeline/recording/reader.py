"""Read a recording back (``rerun.chunk.RrdReader``): for checks and tests, not for the viewer.

:func:`read_recording` raises :class:`~csm_pipeline.recording.stream.RecordingError` for a file that is not
an ``.rrd``, is truncated (no footer: every file this package writes has one) or holds no recording.
"""

from __future__ import annotations

import warnings
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from csm_pipeline.recording.run import ALIGNED_TIMELINE
from csm_pipeline.recording.stream import RecordingError


@dataclass
class RecordingContents:
    """What a recording holds: per entity path, its static components (last value of each) and its temporal
    chunks (Arrow record batches, decoded on demand)."""

    path: Path
    application_id: str
    blueprints: int
    static: dict[str, dict[str, list]] = field(default_factory=dict)
    temporal: dict[str, list[pa.RecordBatch]] = field(default_factory=dict)
    views: list[dict[str, str]] = field(default_factory=list)  # the first blueprint's views: kind, name, origin

    @property
    def entities(self) -> set[str]:
        return set(self.static) | set(self.temporal)

    def _rows(self, entity: str, component: str, timeline: str) -> tuple[np.ndarray, pa.ChunkedArray]:
        batches = [
            b for b in self.temporal.get(entity, []) if timeline in b.schema.names and component in b.schema.names
        ]
        if not batches:
            return np.zeros(0), pa.chunked_array([], type=pa.null())
        times = [b.column(timeline) for b in batches]
        if pa.types.is_duration(times[0].type):
            stamps = np.concatenate([t.cast(pa.int64()).to_numpy() for t in times]).astype(np.float64) * 1e-9
        else:
            stamps = np.concatenate([t.to_numpy() for t in times])
        values = pa.chunked_array([b.column(component) for b in batches])
        order = np.argsort(stamps, kind="stable")
        return stamps[order], values.take(pa.array(order))

    def component(self, entity: str, component: str, timeline: str = ALIGNED_TIMELINE) -> tuple[np.ndarray, list]:
        """The rows of one component on one timeline (by default ``aligned_time``, which every temporal entity is
        on), sorted by time: times (s for duration timelines, the
        integers of sequence timelines) and one value (a list of instances) per row."""
        stamps, values = self._rows(entity, component, timeline)
        return stamps, values.to_pylist()

    def scalars(self, entity: str, timeline: str = ALIGNED_TIMELINE) -> tuple[np.ndarray, np.ndarray]:
        """A ``Scalars`` entity on one timeline: times (K,) and values, (K,) for one series, (K, n) for n series
        (every row a batch of n scalars)."""
        stamps, values = self._rows(entity, "Scalars:scalars", timeline)
        if len(values) == 0:
            return stamps, np.zeros(0)
        lengths = pc.list_value_length(values).to_numpy(zero_copy_only=False)
        if not np.all(lengths == lengths[0]):
            raise ValueError(f"{entity}: rows with different numbers of scalars")
        flat = pc.list_flatten(values).to_numpy(zero_copy_only=False).astype(float)
        return stamps, flat if lengths[0] == 1 else flat.reshape(len(lengths), int(lengths[0]))


def read_recording(path: Path | str) -> RecordingContents:
    from rerun.chunk import RrdReader

    path = Path(path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a file without footer (truncated) only warns in Rerun
        try:
            reader = RrdReader(path)
            recordings = reader.recordings()
            blueprints = reader.blueprints()
            if not recordings:
                raise RecordingError(path, "no recording in the file")
            chunks = list(reader.store(store=recordings[0]).stream())
            views = _views(reader.store(store=blueprints[0]).stream()) if blueprints else []
        except RecordingError:
            raise
        except (RuntimeError, ValueError, OSError, Warning) as exc:
            raise RecordingError(path, f"not a complete Rerun recording: {exc}") from None
    static: dict[str, dict[str, list]] = defaultdict(dict)
    temporal: dict[str, list[pa.RecordBatch]] = defaultdict(list)
    for chunk in chunks:
        batch = chunk.to_record_batch()
        if not chunk.is_static:
            temporal[chunk.entity_path].append(batch)
            continue
        for name in batch.schema.names:
            if not name.startswith("rerun.controls"):
                values = batch.column(name).to_pylist()
                if values and values[-1] is not None:
                    static[chunk.entity_path][name] = values[-1]
    return RecordingContents(path, recordings[0].application_id, len(blueprints), dict(static), dict(temporal), views)


_VIEW_FIELDS = {
    "ViewBlueprint:class_identifier": "kind",
    "ViewBlueprint:display_name": "name",
    "ViewBlueprint:space_origin": "origin",
}


def _views(chunks) -> list[dict[str, str]]:
    views: dict[str, dict[str, str]] = defaultdict(dict)
    for chunk in chunks:
        batch = chunk.to_record_batch()
        for column, key in _VIEW_FIELDS.items():
            if column in batch.schema.names:
                for value in batch.column(column).to_pylist():
                    if value:
                        views[chunk.entity_path][key] = value[0]
    return [view for view in views.values() if "kind" in view]

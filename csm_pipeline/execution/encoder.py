"""Optional joint encoder model: quantisation and seeded noise on the measured positions (off by default).

The noise is drawn once, from the seed, into a table of ``TABLE_TICKS`` ticks that the control ticks cycle
through, so a run is deterministic for its seed and the per-tick cost is one lookup.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from csm_pipeline.errors import ConfigError

TABLE_TICKS = 1 << 14


@dataclass(frozen=True)
class Encoder:
    """``resolution`` per joint (rad or m per count; 0 = exact), ``noise_std`` per joint (rad or m)."""

    resolution: np.ndarray
    noise_std: np.ndarray
    seed: int
    _noise: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        for name in ("resolution", "noise_std"):
            values = np.asarray(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(values) & (values >= 0)):
                raise ConfigError("encoder", name, values.tolist(), "must be finite and >= 0")
        rng = np.random.default_rng(self.seed)
        noise = rng.normal(size=(TABLE_TICKS, len(self.noise_std))) * np.asarray(self.noise_std, dtype=float)
        object.__setattr__(self, "_noise", noise)

    def measure(self, q: np.ndarray, tick: int) -> np.ndarray:
        measured = q + self._noise[tick % TABLE_TICKS]
        resolution = np.asarray(self.resolution, dtype=float)
        quantised = np.where(
            resolution > 0, np.round(measured / np.where(resolution > 0, resolution, 1.0)) * resolution, measured
        )
        return quantised

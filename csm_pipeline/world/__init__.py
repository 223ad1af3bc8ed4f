"""The world: the simulated arm that runs (plant, drives, friction, sensors, model error), apart from the
nominal model the controllers are built from."""

from csm_pipeline.world.truth import (
    DEFAULT_MODEL_ERROR,
    WORLD_PROFILES,
    World,
    WorldConfig,
    build_world,
    resolution_changes,
)

__all__ = ["DEFAULT_MODEL_ERROR", "WORLD_PROFILES", "World", "WorldConfig", "build_world", "resolution_changes"]

"""Identification: the arm's parameters from its own motion (excitation, measurement, base parameters, a
physically consistent model written as a robot folder). See docs/identification.md."""

from csm_pipeline.identification.identify import (
    IdentifyOutcome,
    IdentifyRequest,
    identify_robot,
)

__all__ = ["IdentifyOutcome", "IdentifyRequest", "identify_robot"]

"""Threat model: ivory uncertainty radius, surviving candidates, risk test (§III-B-1)."""

from dodgelab.threat.ivory import (
    Risk,
    ThreatSet,
    assess_risk,
    ivory_radius,
    ivory_radius_rate,
    risk_of,
    surviving,
)

__all__ = ["Risk", "ThreatSet", "assess_risk", "ivory_radius", "ivory_radius_rate", "risk_of",
           "surviving"]

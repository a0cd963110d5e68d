"""rvops: mission-operations replay and collision-risk analysis for spacecraft rendezvous."""

__version__ = "0.1.0"

"""Scenario simulation: scenario files (``scenario``) and the closed-loop pass (``simulate``)."""

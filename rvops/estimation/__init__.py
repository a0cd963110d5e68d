"""Relative navigation: measurement models, CW Kalman filter, J2 UKF, consistency tools
(docs/filters.md)."""

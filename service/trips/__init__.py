"""Trips: requests to drive a chair to a point, their status and telemetry (the control plane drives them)."""

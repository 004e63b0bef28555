"""Trips: requests to drive a chair to a point, their lifecycle, runner and telemetry."""

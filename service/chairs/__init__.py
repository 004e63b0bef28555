"""Registered wheelchairs: profile, persisted pose and status."""

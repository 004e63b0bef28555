"""Alerts: what a caregiver must be told, raised from the stored state and kept until its cause clears."""

"""Routines: trips on a schedule ("dining room by 12:00 every day"), their occurrences and the agenda."""

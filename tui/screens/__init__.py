"""Screens of the study flow, one a file (start, onboarding, ready, round, surveys, end)."""

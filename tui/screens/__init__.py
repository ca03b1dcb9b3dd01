"""Screens of the study flow, one a file (start, onboarding, round, surveys, end)."""

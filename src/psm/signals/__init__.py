"""Signals and systems: state-space models, the seeded disturbance, time histories of
the engines' runs and the pointing jitter of a record."""

"""Synthetic winter road scenes with grip labels, rendered through a calibrated camera."""

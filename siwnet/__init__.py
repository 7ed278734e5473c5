"""SIWNet runtime: winter road friction with an uncertainty interval from one camera frame."""

__version__ = "0.1.0"

"""Diagnostics of trained runs: where accuracy is lost (the real-photo ladder)."""

"""Shared node runtime of the CTAMD suite."""

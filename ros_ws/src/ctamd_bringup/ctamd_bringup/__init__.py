"""CTAMD suite bringup: node list, supervisor, profiles, recorder, bag analysis."""

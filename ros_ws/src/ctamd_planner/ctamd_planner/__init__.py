"""CTAMD trajectory planner core (no rclpy): phase-plane parametrisation,
Nelder–Mead optimiser, reference optimum, cubic baseline, plans and cache."""

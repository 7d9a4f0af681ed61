"""Test support of the CTAMD suite, shared by every test folder, the benchmarks and the
bringup supervisor.

- :mod:`ctamd_testing.process` — node processes: environment, command, start, log, stop;
- :mod:`ctamd_testing.domain` — the free-domain picker (also ``python -m ctamd_testing.domain``);
- :mod:`ctamd_testing.ros` — the rclpy harness (the only module here that imports rclpy);
- :mod:`ctamd_testing.diagnostics` — /diagnostics key-values as typed fields;
- :mod:`ctamd_testing.plans` — the on-disk cache of solved plans;
- :mod:`ctamd_testing.fixtures` — pytest fixtures (ros_domain, rclpy_context).
"""

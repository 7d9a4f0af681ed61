"""Issue 12, small defects found on the way (one test each)."""
from __future__ import annotations


def test_the_lockstep_qos_is_defined_once_in_ctamd_runtime():
    """The sim's and the driver's lock-step QoS are one object (they must match to match in DDS)."""
    from ctamd_driver import driver_node
    from ctamd_runtime import run
    from ctamd_sim import sim_node
    assert sim_node.LOCKSTEP_QOS is run.LOCKSTEP_QOS
    assert driver_node.LOCKSTEP_QOS is run.LOCKSTEP_QOS
    assert run.LOCKSTEP_QOS.depth == 2000

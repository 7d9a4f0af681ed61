"""How long a stopping node's clean-up is safe from follow-up signals (no rclpy: ctamd_testing uses it too).

A ``ros2 launch`` Ctrl-C is a SIGINT to every process of the group, then launch's own SIGINT 0-500 ms
later, SIGTERM after 5 s and SIGKILL later: ``run_node`` only notes a signal within GRACE_S of the first
and forces the exit on a later one.  Whoever stops a node escalates after GRACE_S, never within it.
"""
GRACE_S = 8.0          # > launch's SIGTERM (5 s after its SIGINT, itself up to 0.5 s late), < its SIGKILL

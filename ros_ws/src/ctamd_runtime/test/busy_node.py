"""A node for the run_node tests: publishes as fast as its timer runs.

argv[1] picks a behaviour; argv[2] (optional) is how long its clean-up
(on_exit) works, in s, so that later signals land in the middle of it.
"""
import sys
import time

from rclpy.node import Node
from std_msgs.msg import UInt64

from ctamd_runtime.run import callback_errors, run_node


class Busy(Node):
    def __init__(self, mode: str):
        super().__init__('busy')
        if mode == 'bad_config':
            raise ValueError('rate must be > 0, got -1')
        if mode == 'crash':
            raise RuntimeError('a real bug')
        self.pub = self.create_publisher(UInt64, 'count', 10)
        self.n = 0
        self.create_timer(0.0005, self.tick)
        self.mode = mode
        print('[busy] spinning', flush=True)

    def tick(self):
        # busy callbacks that publish: where a Ctrl-C used to land
        for _ in range(20):
            self.n += 1
            self.pub.publish(UInt64(data=self.n))
        if self.mode == 'raise' and self.n % 2000 == 0 and self.n <= 6000:
            raise RuntimeError(f'a callback bug at n={self.n}')
        if self.mode in ('finish', 'raise', 'stop_raises') and self.n >= 8000:
            self.done = True

    def destroy_node(self):
        print('[busy] destroyed', flush=True)
        super().destroy_node()


def stop(node):
    if node.mode == 'stop_raises':
        raise RuntimeError('on_stop failed')


def final(node, exit_s: float):
    t_end = time.monotonic() + exit_s
    while time.monotonic() < t_end:          # Python work, where a signal lands
        time.sleep(0.01)
    print(f'[busy] final: published={node.n} callback_errors={callback_errors.count}', flush=True)


if __name__ == '__main__':
    mode = sys.argv[1] if len(sys.argv) > 1 else 'run'
    exit_s = float(sys.argv[2]) if len(sys.argv) > 2 else 0.0
    sys.exit(run_node(lambda: Busy(mode), name='busy', config_errors=(ValueError,),
                      finished=lambda node: getattr(node, 'done', False), on_stop=stop,
                      on_exit=lambda node: final(node, exit_s)))

"""A node for the run_node tests: publishes as fast as its timer runs; argv[1] picks a behaviour."""
import sys

from rclpy.node import Node
from std_msgs.msg import UInt64

from ctamd_runtime.run import run_node


class Busy(Node):
    def __init__(self, mode: str):
        super().__init__('busy')
        if mode == 'bad_config':
            raise ValueError('rate must be > 0, got -1')
        self.pub = self.create_publisher(UInt64, 'count', 10)
        self.n = 0
        self.create_timer(0.0005, self.tick)
        self.mode = mode

    def tick(self):
        # busy callbacks that publish: where a Ctrl-C used to land
        for _ in range(20):
            self.n += 1
            self.pub.publish(UInt64(data=self.n))
        if self.mode == 'crash' and self.n >= 2000:
            raise RuntimeError('a real bug')
        if self.mode == 'finish' and self.n >= 2000:
            self.done = True


if __name__ == '__main__':
    mode = sys.argv[1] if len(sys.argv) > 1 else 'run'
    sys.exit(run_node(lambda: Busy(mode), name='busy', config_errors=(ValueError,),
                      finished=lambda node: getattr(node, 'done', False),
                      on_exit=lambda node: print(f'[busy] final: published={node.n}', flush=True)))

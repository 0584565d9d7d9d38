"""A client node in the test process for a terrain_node started as a process (testing.process's
NodeProcess), on the node's DDS domain: the process tests share it."""
import contextlib

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor


@contextlib.contextmanager
def client_node(name: str, domain: int):
    """(node, executor) of a client on its own Context, shut down on leaving."""
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    executor = SingleThreadedExecutor(context=context)
    node = None
    try:
        node = rclpy.create_node(name, context=context)
        executor.add_node(node)
        yield node, executor
    finally:
        if node is not None:
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)

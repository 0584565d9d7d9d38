"""Spinning one terrain node as a program: its own SIGINT and SIGTERM handling, a clean stop."""
from __future__ import annotations

import signal
import sys

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

# How long the spin waits for work before it looks whether a stop was asked for (s).
STOP_POLL_S = 0.1


def run(node_class, program: str, args=None) -> int:
    """Spin one node of node_class until SIGINT, SIGTERM or shutdown; 2 when its parameters are
    refused.

    The signals are handled here, not by rclpy's handlers: those shut the context down from a
    thread of their own, which raced this thread's cleanup (a crash, or a KeyboardInterrupt out
    of the cleanup, in about one stop in ten right after the start). A signal while the node is
    being built interrupts the build; once it spins, a signal ends the spin between callbacks,
    and the cleanup runs on this thread alone."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop_requested: list[int] = []
    spinning = False

    def request_stop(signum, frame):
        if not spinning:
            raise KeyboardInterrupt
        stop_requested.append(signum)

    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    node = None
    executor = SingleThreadedExecutor()
    code = 0
    try:
        node = node_class()
        executor.add_node(node)
        spinning = True
        while not stop_requested and rclpy.ok():
            executor.spin_once(timeout_sec=STOP_POLL_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, rclpy.exceptions.ParameterException) as error:
        print(f"{program}: refusing to start: {error}", file=sys.stderr)
        code = 2
    except Exception:
        # A context shut down from elsewhere under a callback that is still publishing (RCLError
        # "context is invalid") is a normal stop. Anything else is a defect.
        if rclpy.ok():
            raise
    finally:
        spinning = False  # a second signal from here on interrupts the cleanup
        # The executor goes first: its signal guard must not outlive the context.
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return code

"""terrain_lifecycle_node: terrain_node as a managed (rclpy.lifecycle) node.

    unconfigured --configure--> inactive --activate--> active
    configure:  read the parameters, load the terrain, compile the kernels, build the simulator,
                publishers (lifecycle-managed), subscriptions and services
    activate:   start stepping and publishing; the clock restarts (a pause is not caught up);
                a bond on `bond` (id: the node's name) for nav2_lifecycle_manager, as nav2's
                servers make (bond_heartbeat_period, 0.1 s; 0 makes none)
    deactivate: stop stepping; the terrain and bodies are kept, queries still answer,
                explosions are refused as `inactive`, poses are kept for the next step; the bond
                is broken
    cleanup:    release the simulator and every entity (back to unconfigured)
    shutdown:   the same, from any state

A terrain that cannot be built (bad surface file, map that does not fit) fails `configure`
with the reason in the log, and the node stays unconfigured.
"""
from __future__ import annotations

import logging
import sys

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from .bond import HEARTBEAT_PERIOD_S, Bond
from .node import TerrainShell
from .spin import run


class TerrainLifecycleNode(TerrainShell, LifecycleNode):
    def __init__(self, **kwargs) -> None:
        kwargs.setdefault("node_name", "terrain_deform")
        super().__init__(kwargs.pop("node_name"), **kwargs)
        self._declare()
        self.bond: Bond | None = None
        self.declare_parameter("bond_heartbeat_period", HEARTBEAT_PERIOD_S, ParameterDescriptor(
            description="Heartbeat period of the bond with nav2_lifecycle_manager, made on activate, s "
                        "(0: no bond, as nav2_util)",
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=10.0, step=0.0)], read_only=True))

    def _publisher(self, msg_type, topic: str, qos):
        return self.create_lifecycle_publisher(msg_type, topic, qos)

    def _destroy_publisher(self, publisher) -> None:
        self.destroy_lifecycle_publisher(publisher)

    def _break_bond(self) -> None:
        if self.bond is not None:
            self.bond.break_bond()
            self.bond = None

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._build()  # fails, if at all, before it creates any entity
        except (ValueError, OSError) as error:
            self.get_logger().error(f"configure failed: {error}")
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = super().on_activate(state)  # enables the lifecycle publishers
        self._start()
        period = self.get_parameter("bond_heartbeat_period").value
        if period > 0.0 and self.bond is None:
            self.bond = Bond(self, self.get_name(), heartbeat_period_s=period)
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._break_bond()
        self._stop()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._break_bond()
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._break_bond()
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self):
        self._break_bond()
        self._teardown()
        logging.getLogger("terrain_deform").removeHandler(self._bridge)
        return super().destroy_node()


def main(args=None) -> int:
    return run(TerrainLifecycleNode, "terrain_lifecycle_node", args)


if __name__ == "__main__":
    sys.exit(main())

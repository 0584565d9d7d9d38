"""One side of a bond (bond_core's protocol over bond/msg/Status), as nav2's managed servers
keep with nav2_lifecycle_manager.

Each side publishes Status(id, its own instance_id, active=true) every heartbeat period on the
topic; the bond is formed once a Status with the same id and another instance_id arrives
active, and broken when either side sends active=false. Like nav2_util's LifecycleNode, the
server side never times out on a silent manager (the manager watches the heartbeat, not us):
nav2 creates the bond after activate, and destroys it on deactivate.
"""
from __future__ import annotations

import enum
import uuid

from bond.msg import Status
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.timer import Timer

# bondcpp's publisher and subscription (reliable, volatile; keep last 5 and 100).
BOND_PUB_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                          history=HistoryPolicy.KEEP_LAST)
BOND_SUB_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                          history=HistoryPolicy.KEEP_LAST)
BOND_TOPIC = "bond"
HEARTBEAT_PERIOD_S = 0.1  # nav2_util's bond_heartbeat_period default
HEARTBEAT_TIMEOUT_S = 4.0  # what our Status announces (nav2_util sets 4 s)
DEAD_REPEATS = 3  # active=false sent this many times on breaking: a lost sample must not leave it formed


class BondState(enum.IntEnum):
    WAITING = 0  # for the other side's first heartbeat
    ALIVE = 1
    DEAD = 2


class Bond:
    """bond_id: the managed node's name (nav2: get_name(), no namespace)."""

    def __init__(self, node: Node, bond_id: str, topic: str = BOND_TOPIC,
                 heartbeat_period_s: float = HEARTBEAT_PERIOD_S):
        self.node = node
        self.id = bond_id
        self.instance_id = str(uuid.uuid4())
        self.heartbeat_period_s = float(heartbeat_period_s)
        self.state = BondState.WAITING
        self.sister_instance_id: str | None = None
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)  # bondcpp stamps and times on the wall
        self._pub = node.create_publisher(Status, topic, BOND_PUB_QOS)
        self._sub = node.create_subscription(Status, topic, self._on_status, BOND_SUB_QOS)
        self._timer: Timer | None = node.create_timer(self.heartbeat_period_s, self._heartbeat, clock=self._steady)
        self._heartbeat()

    @property
    def formed(self) -> bool:
        return self.state == BondState.ALIVE

    def _publish(self, active: bool) -> None:
        msg = Status(id=self.id, instance_id=self.instance_id, active=active,
                     heartbeat_timeout=HEARTBEAT_TIMEOUT_S, heartbeat_period=self.heartbeat_period_s)
        msg.header.stamp = self._steady.now().to_msg()
        self._pub.publish(msg)

    def _heartbeat(self) -> None:
        if self.state != BondState.DEAD:
            self._publish(True)

    def _on_status(self, msg: Status) -> None:
        if msg.id != self.id or msg.instance_id == self.instance_id or self.state == BondState.DEAD:
            return  # another bond, or our own heartbeat
        if self.sister_instance_id is None:
            self.sister_instance_id = msg.instance_id
        elif msg.instance_id != self.sister_instance_id:
            return  # a third party on our id
        if msg.active:
            self.state = BondState.ALIVE
        else:  # the other side broke the bond: acknowledge, as bondcpp does
            self.state = BondState.DEAD
            self._publish(False)

    def break_bond(self) -> None:
        """Tell the other side we are going, and release the entities."""
        if self._timer is None:
            return
        for _ in range(DEAD_REPEATS):
            self._publish(False)
        self.state = BondState.DEAD
        self.node.destroy_timer(self._timer)
        self.node.destroy_subscription(self._sub)
        self.node.destroy_publisher(self._pub)
        self._timer = None

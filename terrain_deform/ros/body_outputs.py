"""Each body's topics: bodies/<name>/wrench and bodies/<name>/contact every step, and for a
dynamic body bodies/<name>/odom and its pose on /tf under its odometry's child frame (a
simulator's ground truth, with tf2_ros's TransformBroadcaster QoS). The node owns one and hands
it each step's report."""
from __future__ import annotations

from geometry_msgs.msg import TransformStamped, WrenchStamped
from nav_msgs.msg import Odometry
from terrain_deform_msgs.msg import BodyContact
from tf2_msgs.msg import TFMessage

from ..core.bodies import BodyReport
from ..core.types import BodyMode
from . import convert
from .qos import STREAM
from .tf_input import TF_QOS


class BodyOutputs:
    def __init__(self, node, bodies, dynamic_frames: dict[str, str], frame_id: str):
        """node: the TerrainShell whose publishers these are; bodies the configured ones;
        dynamic_frames each dynamic body's odometry child frame."""
        self._frame = frame_id
        self._child_frames = dict(dynamic_frames)
        self.wrench_pubs, self.contact_pubs, self.odom_pubs = {}, {}, {}
        for body in bodies:
            n = body.name
            self.wrench_pubs[n] = node._publisher(WrenchStamped, f"bodies/{n}/wrench", STREAM)
            self.contact_pubs[n] = node._publisher(BodyContact, f"bodies/{n}/contact", STREAM)
            if body.mode == BodyMode.DYNAMIC:
                self.odom_pubs[n] = node._publisher(Odometry, f"bodies/{n}/odom", STREAM)
        self.tf_pub = node._publisher(TFMessage, "/tf", TF_QOS) if self._child_frames else None
        # One message per body and topic, filled anew each step.
        self._msgs = {b.name: (WrenchStamped(), BodyContact(), Odometry()) for b in bodies}
        self._transforms = {name: TransformStamped() for name in self._child_frames}

    @property
    def publishers(self) -> list:
        return [*self.wrench_pubs.values(), *self.contact_pubs.values(), *self.odom_pubs.values(),
                *([self.tf_pub] if self.tf_pub is not None else [])]

    def publish(self, bodies: list[BodyReport], stamp) -> None:
        """One step's reports, all stamped `stamp`; the dynamic bodies' poses in one TFMessage."""
        frame = self._frame
        transforms: list[TransformStamped] = []
        for body in bodies:
            wrench, contact, odometry = self._msgs[body.name]
            self.wrench_pubs[body.name].publish(convert.wrench_msg(body, frame, stamp, wrench))
            self.contact_pubs[body.name].publish(convert.contact_msg(body, frame, stamp, contact))
            if body.name in self.odom_pubs:
                child = self._child_frames[body.name]
                self.odom_pubs[body.name].publish(convert.odometry_msg(body, frame, child, stamp, odometry))
                transforms.append(convert.body_transform(body, frame, child, stamp, self._transforms[body.name]))
        if transforms and self.tf_pub is not None:
            self.tf_pub.publish(TFMessage(transforms=transforms))

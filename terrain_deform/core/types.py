"""The kinds a body comes in: its mode and its shape, as IntEnums (the compiled kernels get their
int values). Both parse the lower-case names the parameters and the API use; comparing one with
a string raises, so that a comparison left over from the strings cannot be silently false."""
from __future__ import annotations

from enum import IntEnum


class _Named(IntEnum):
    @classmethod
    def parse(cls, value):
        """A member from itself, its int value or its lower-case name; ValueError otherwise."""
        if isinstance(value, cls):
            return value
        if isinstance(value, str):
            try:
                return cls[value.upper()]
            except KeyError:
                pass
        elif isinstance(value, int) and not isinstance(value, bool) and value in cls._value2member_map_:
            return cls(value)
        raise ValueError(f"{value!r} is not one of {cls.names()}")

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(member.name.lower() for member in cls)

    def __str__(self) -> str:
        return self.name.lower()

    def __format__(self, spec: str) -> str:
        return format(str(self), spec)

    def __eq__(self, other):
        if isinstance(other, str):
            kind = type(self).__name__
            raise TypeError(f"compare a {kind} with {kind}.{other.upper()}, not {other!r}")
        return int(self) == other

    def __ne__(self, other):
        return not self == other

    __hash__ = IntEnum.__hash__


class BodyMode(_Named):
    KINEMATIC = 0  # the pose comes from the stack
    DYNAMIC = 1  # integrated under gravity and the contact
    RIG = 2  # a test rig's wheel: horizontal velocity and angular velocity held, free to sink


class BodyShape(_Named):
    SPHERE = 0
    CYLINDER = 1  # axis along the body's y (the ROS wheel convention): radius, width
    BOX = 2  # edges along the body's x, y, z
    # An open box, sized as a box: its mouth faces the body's +x, its floor is its -z face, its
    # lip the edge between them. The soil meets it as a box (the kernels see BOX); it cuts with its
    # lip and holds what it cuts (core.cutting).
    BUCKET = 3

    @property
    def contact_shape(self) -> BodyShape:
        """The shape the contact kernels meet: a bucket's outside is a box."""
        return BodyShape.BOX if self == BodyShape.BUCKET else self

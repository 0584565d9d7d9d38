"""terrain_deform: physically based real-time deformable terrain for ROS 2."""

__version__ = "0.1.0"

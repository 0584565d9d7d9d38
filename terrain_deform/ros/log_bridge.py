"""The core's standard-library logging into a node's ROS logger."""
from __future__ import annotations

import logging


class LogBridge(logging.Handler):
    """Routes records of the `terrain_deform` loggers to ros_logger at their level."""

    def __init__(self, ros_logger):
        super().__init__()
        self._ros = ros_logger

    def emit(self, record):
        text = self.format(record)
        if record.levelno >= logging.ERROR:
            self._ros.error(text)
        elif record.levelno >= logging.WARNING:
            self._ros.warning(text)
        else:
            self._ros.info(text)

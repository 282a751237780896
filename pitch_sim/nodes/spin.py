"""The common ``main`` body of the plant and controller nodes."""

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from .. import dds
from ..validation import ParameterError


def spin_node(node_class, name, args=None):
    """Init rclpy, build ``node_class()``, spin it on a SingleThreadedExecutor until Ctrl-C or
    shutdown, clean up; returns the exit code (2 when a parameter is invalid at start).
    The Fast DDS profile is config/fastdds.xml unless FASTRTPS_DEFAULT_PROFILES_FILE names
    another (``dds.apply``)."""
    try:
        dds.apply()
    except ParameterError as exc:
        rclpy.logging.get_logger(name).error(str(exc))
        return 2
    rclpy.init(args=args)
    try:
        node = node_class()
    except ParameterError as exc:
        rclpy.logging.get_logger(name).error(str(exc))
        rclpy.try_shutdown()
        return 2
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0

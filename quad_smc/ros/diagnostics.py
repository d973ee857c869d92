"""What a node says about itself: a runtime's events into its log, its state on ``/diagnostics``."""
from __future__ import annotations


def log_events(node, events: list[tuple[str, str]]) -> None:
    """A runtime's events (level, text) into the node's log, and the list emptied. (rclpy's logger wants
    one severity per call site: one call each.)"""
    log = node.get_logger()
    for level, text in events:
        if level == "error":
            log.error(text)
        elif level == "warning":
            log.warning(text)
        else:
            log.info(text)
    events.clear()


def publish_status(node, publisher, level: int, message: str, values: dict, hardware_id: str = "",
                   stamp=None) -> None:
    """One DiagnosticStatus named after the node, in a DiagnosticArray stamped now (or ``stamp``)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    status = DiagnosticStatus(name=node.get_fully_qualified_name(), level=level, message=message,
                              hardware_id=hardware_id, values=[KeyValue(key=k, value=v) for k, v in values.items()])
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = stamp if stamp is not None else node.get_clock().now().to_msg()
    publisher.publish(msg)


def mode_level(mode: str) -> int:
    """The DiagnosticStatus level of a controller mode: OK flying or on the ground, WARN in failsafe, ERROR in an
    emergency stop."""
    from diagnostic_msgs.msg import DiagnosticStatus
    return {"armed": DiagnosticStatus.OK, "disarmed": DiagnosticStatus.OK, "landing": DiagnosticStatus.OK,
            "failsafe": DiagnosticStatus.WARN}.get(mode, DiagnosticStatus.ERROR)

"""What twin_node and calibrator_node share as managed (lifecycle) nodes."""

from __future__ import annotations

from typing import Any

from lifecycle_msgs.srv import ChangeState
from rclpy._rclpy_pybind11 import RCLError
from rclpy.lifecycle import LifecycleNode

# transition state -> the primary state it leads to on success
GOAL = {"configuring": "inactive", "activating": "active", "deactivating": "inactive",
        "cleaningup": "unconfigured", "shuttingdown": "finalized",
        "errorprocessing": "unconfigured"}


def lifecycle_state(node: LifecycleNode) -> str:
    """The node's lifecycle state label: unconfigured, inactive, active, finalized, ..."""
    return str(node._state_machine.current_state[1])  # noqa: SLF001 - rclpy has no getter


def reported_state(node: LifecycleNode) -> str:
    """The state to report: a transition's goal while its callback runs (a status
    published from on_activate says 'active'), else the current primary state."""
    state = lifecycle_state(node)
    return GOAL.get(state, state)


def guard_change_state(node: LifecycleNode) -> None:
    """Make ``~/change_state`` answer ``success=False`` to a transition that does not exist
    from the current state (rclpy Jazzy raises RCLError out of the executor instead, which
    ends the node's spin; rclcpp answers false)."""
    service = getattr(node, "_service_change_state", None)
    if service is None:
        return
    inner = service.callback

    def callback(request: ChangeState.Request, response: ChangeState.Response) -> Any:
        try:
            return inner(request, response)
        except RCLError as exc:
            node.get_logger().warning(
                f"lifecycle transition {request.transition.id} "
                f"{request.transition.label!r} refused in state {lifecycle_state(node)}: "
                f"{str(exc).split(',')[0]}")
            response.success = False
            return response

    service.callback = callback

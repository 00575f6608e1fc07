"""The base of every lifecycle node of the stack: a transition request can be refused, never fatal.

rclpy's lifecycle service (``~/change_state``) hands a request straight to the state machine; in the
Jazzy wheel (rclpy 7.1.6) a transition that is not available from the current state raises
``RCLError: Transition is not registered`` out of the service callback, the executor re-raises it and
the node dies (ros2/rclpy#1209). For a controller that is walking a robot, that turns a client's
mistake into the drives being disabled mid-step. :class:`ManagedNode` answers such a request as
failed, with the reason in the log and in :attr:`last_transition_error`, and the node goes on.

It also makes errors inside a transition callback visible (rclpy swallows the exception and moves to
``ErrorProcessing`` without a word) and gives every node one error handling: ``on_error`` calls
:meth:`ManagedNode.release`, which a subclass implements to disable its drives and free its resources,
then the node is back in ``unconfigured`` and can be configured again.
"""

from __future__ import annotations

import threading
import traceback

from lifecycle_msgs.msg import Transition
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

__all__ = ["ManagedNode", "TransitionRefused"]


class TransitionRefused(ValueError):
    """A transition that the current state does not offer, or that the node could not carry out."""


class ManagedNode(LifecycleNode):
    """A lifecycle node whose transitions are requested through :meth:`request_transition`, by the
    ``change_state`` service and by the node itself (autostart) alike."""

    def __init__(self, node_name: str, **node_options):
        super().__init__(node_name, **node_options)
        self.last_transition_error = ""
        self.refused_transitions = 0
        # One transition at a time: a multi-threaded executor may serve two change_state requests at once.
        self._transition_lock = threading.Lock()
        self._service_change_state.callback = self._on_change_state

    # ------------------------------------------------------------ what subclasses implement
    def release(self) -> None:
        """Disable the drives and free what configure acquired; safe to call in any state, twice."""

    def stop(self) -> None:
        """At the end of the process: everything :meth:`release` does, and whatever else the node runs."""
        self.release()

    # ------------------------------------------------------------ transitions
    @property
    def state_label(self) -> str:
        return self._state_machine.current_state[1]

    def available_transitions(self) -> dict[int, str]:
        """The transitions the current state offers, id -> label."""
        return {description[0]: description[1] for description in self._state_machine.available_transitions}

    def request_transition(self, transition_id: int = 0, label: str = "") -> TransitionCallbackReturn:
        """Carry out a transition by id or label, or raise :class:`TransitionRefused` saying why not."""
        with self._transition_lock:
            transition_id = self._resolve(transition_id, label)
            try:
                return self._LifecycleNodeMixin__change_state(transition_id)
            except Exception as error:  # noqa: BLE001 -- the state machine's own refusal: answered, not fatal
                raise self._refused(f"transition {transition_id} failed in state {self.state_label}: "
                                    f"{type(error).__name__}: {error}") from None

    def trigger_configure(self) -> TransitionCallbackReturn:
        return self._trigger(Transition.TRANSITION_CONFIGURE)

    def trigger_activate(self) -> TransitionCallbackReturn:
        return self._trigger(Transition.TRANSITION_ACTIVATE)

    def trigger_deactivate(self) -> TransitionCallbackReturn:
        return self._trigger(Transition.TRANSITION_DEACTIVATE)

    def trigger_cleanup(self) -> TransitionCallbackReturn:
        return self._trigger(Transition.TRANSITION_CLEANUP)

    def trigger_shutdown(self) -> TransitionCallbackReturn:
        shutdown = [i for i, label in self.available_transitions().items() if label == "shutdown"]
        return self._trigger(shutdown[0] if shutdown else Transition.TRANSITION_UNCONFIGURED_SHUTDOWN)

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.get_logger().error(f"error while {state.label}: drives disabled, resources released "
                                f"({self.last_transition_error or 'no reason given'})")
        try:
            self.release()
        except Exception as error:  # noqa: BLE001 -- still report; a failed release must not hide the error
            self.get_logger().error(f"release after the error failed: {type(error).__name__}: {error}")
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    # ------------------------------------------------------------ inside
    def _trigger(self, transition_id: int) -> TransitionCallbackReturn:
        try:
            return self.request_transition(transition_id)
        except TransitionRefused:
            return TransitionCallbackReturn.FAILURE

    def _on_change_state(self, request, response):
        try:
            result = self.request_transition(request.transition.id, request.transition.label)
        except TransitionRefused:
            response.success = False
            return response
        response.success = result == TransitionCallbackReturn.SUCCESS
        return response

    def _resolve(self, transition_id: int, label: str) -> int:
        available = self.available_transitions()
        if label:
            by_label = [i for i, name in available.items() if name == label]
            if not by_label:
                raise self._refused(f"no transition {label!r} from state {self.state_label} "
                                    f"(available: {sorted(set(available.values()))})")
            return by_label[0]
        if transition_id not in available:
            raise self._refused(f"transition {transition_id} is not available from state {self.state_label} "
                                f"(available: {sorted(available.items())})")
        return transition_id

    def _refused(self, reason: str) -> TransitionRefused:
        self.refused_transitions += 1
        self.last_transition_error = reason
        # throttled: a client hammering change_state must not cost the robot's CPU a log line a request
        self.get_logger().warning(f"transition refused ({self.refused_transitions} so far): {reason}",
                                  throttle_duration_sec=1.0)
        return TransitionRefused(reason)

    def _LifecycleNodeMixin__execute_callback(self, current_state_id: int, previous_state: LifecycleState):
        """rclpy's, with the exception logged: a callback that raises is an error, and says which."""
        callback = self._callbacks.get(current_state_id)
        if callback is None:
            return TransitionCallbackReturn.SUCCESS
        try:
            return callback(previous_state)
        except Exception as error:  # noqa: BLE001 -- rclpy moves to ErrorProcessing; the reason is kept
            self.last_transition_error = f"{callback.__name__}: {type(error).__name__}: {error}"
            self.get_logger().error(f"{self.last_transition_error}\n{traceback.format_exc()}")
            return TransitionCallbackReturn.ERROR

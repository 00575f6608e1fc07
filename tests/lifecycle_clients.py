"""Lifecycle abuse from a client: every transition id and label a state does not offer, in bursts.

Used by the tests of the managed-node base (in process) and of the stack's lifecycle nodes (as
processes): the requests go through each node's real ``change_state`` service.
"""

from __future__ import annotations

import time

from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState

LABELS = ("configure", "activate", "deactivate", "cleanup", "shutdown", "create", "destroy", "on_configure_success",
          "transition_success", "bogus", "CONFIGURE", " activate")
BURST = 8


def wait(executor, futures, timeout: float = 60.0):
    deadline = time.monotonic() + timeout
    while not all(f.done() for f in futures) and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    assert all(f.done() for f in futures), f"{sum(not f.done() for f in futures)} requests unanswered"
    return [f.result() for f in futures]


def ready(executor, service, timeout: float = 60.0):
    deadline = time.monotonic() + timeout
    while not service.service_is_ready() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    assert service.service_is_ready()
    return service


class LifecycleClient:
    """The lifecycle services of the node ``name`` (fully qualified), through ``node`` and ``executor``."""

    def __init__(self, node, executor, name: str):
        self.executor = executor
        self.change = ready(executor, node.create_client(ChangeState, f"{name}/change_state"))
        self.get = ready(executor, node.create_client(GetState, f"{name}/get_state"))
        self.available = ready(executor, node.create_client(GetAvailableTransitions,
                                                            f"{name}/get_available_transitions"))

    def state(self) -> int:
        return wait(self.executor, [self.get.call_async(GetState.Request())])[0].current_state.id

    def offered(self) -> tuple[set[int], set[str]]:
        answer = wait(self.executor, [self.available.call_async(GetAvailableTransitions.Request())])[0]
        items = answer.available_transitions
        return {item.transition.id for item in items}, {item.transition.label for item in items}

    def send(self, transition_id=0, label="") -> bool:
        return self.send_all([(transition_id, label)])[0]

    def send_all(self, transitions) -> list[bool]:
        """Requests in bursts of BURST (the service's reply queue keeps the last 10: a larger burst loses
        replies in DDS, not in the node)."""
        answers = []
        for start in range(0, len(transitions), BURST):
            futures = [self.change.call_async(ChangeState.Request(transition=Transition(id=i, label=label)))
                       for i, label in transitions[start:start + BURST]]
            answers += [answer.success for answer in wait(self.executor, futures)]
        return answers

    def abuse(self) -> int:
        """Every transition id (0-255) and label the current state does not offer, twice, at once."""
        before = self.state()
        ids, labels = self.offered()
        unavailable = [(i, "") for i in range(256) if i not in ids] + [(0, label) for label in LABELS
                                                                         if label not in labels]
        answers = self.send_all(unavailable * 2)
        assert not any(answers), [t for t, ok in zip(unavailable * 2, answers, strict=True) if ok]
        assert self.state() == before
        return len(answers)

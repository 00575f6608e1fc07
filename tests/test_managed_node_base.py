"""ManagedNode over its real change_state service: every transition id and label, in every state.

A transition the current state does not offer is answered as failed and leaves the state as it was; a
transition callback that raises ends in ``unconfigured`` with the node's resources released and the
reason kept; the node answers every request throughout.
"""

from __future__ import annotations

import os

import pytest
import rclpy
from hzd_ros.managed_node import ManagedNode
from lifecycle_clients import LifecycleClient
from lifecycle_msgs.msg import State, Transition
from rclpy.executors import MultiThreadedExecutor
from rclpy.lifecycle import TransitionCallbackReturn


class Probe(ManagedNode):
    """A node that counts its releases and can be told to fail in activate."""

    def __init__(self, **options):
        super().__init__("managed_probe", **options)
        self.releases = 0
        self.raise_in_activate = False
        self.configured = False

    def on_configure(self, state):
        self.configured = True
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        if self.raise_in_activate:
            raise RuntimeError("drive bus not answering")
        return super().on_activate(state)

    def on_cleanup(self, state):
        self.release()
        return TransitionCallbackReturn.SUCCESS

    def release(self):
        self.releases += 1
        self.configured = False


@pytest.fixture
def graph():
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    probe = Probe(context=context)
    client = rclpy.create_node("managed_probe_client", context=context)
    executor = MultiThreadedExecutor(num_threads=4, context=context)
    executor.add_node(probe)
    executor.add_node(client)
    yield probe, client, executor
    executor.shutdown()
    probe.destroy_node()
    client.destroy_node()
    rclpy.shutdown(context=context)


def test_every_unavailable_transition_is_refused_in_every_state(graph):
    probe, node, executor = graph
    clients = LifecycleClient(node, executor, "/managed_probe")
    sent = clients.abuse()                                             # unconfigured
    assert clients.send(Transition.TRANSITION_CONFIGURE) and clients.state() == State.PRIMARY_STATE_INACTIVE
    sent += clients.abuse()
    assert clients.send(label="activate") and clients.state() == State.PRIMARY_STATE_ACTIVE
    sent += clients.abuse()
    assert clients.send(Transition.TRANSITION_DEACTIVATE) and clients.state() == State.PRIMARY_STATE_INACTIVE
    assert clients.send(Transition.TRANSITION_CLEANUP) and clients.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert clients.send(label="shutdown") and clients.state() == State.PRIMARY_STATE_FINALIZED
    sent += clients.abuse()                                            # finalized: nothing is offered
    assert probe.refused_transitions == sent
    assert "not available from state" in probe.last_transition_error or "no transition" in probe.last_transition_error


def test_a_transition_that_raises_releases_and_returns_to_unconfigured(graph):
    probe, node, executor = graph
    clients = LifecycleClient(node, executor, "/managed_probe")
    probe.raise_in_activate = True
    assert clients.send(Transition.TRANSITION_CONFIGURE)
    assert not clients.send(Transition.TRANSITION_ACTIVATE)
    assert clients.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert probe.releases == 1 and not probe.configured
    assert "drive bus not answering" in probe.last_transition_error
    probe.raise_in_activate = False                                    # the node can be brought up again
    assert clients.send(Transition.TRANSITION_CONFIGURE) and clients.send(Transition.TRANSITION_ACTIVATE)
    assert clients.state() == State.PRIMARY_STATE_ACTIVE


def test_the_node_s_own_triggers_refuse_instead_of_raising(graph):
    probe, _, _ = graph
    assert probe.trigger_activate() == TransitionCallbackReturn.FAILURE        # unconfigured: not offered
    assert probe.trigger_configure() == TransitionCallbackReturn.SUCCESS
    assert probe.trigger_configure() == TransitionCallbackReturn.FAILURE       # twice
    assert probe.trigger_shutdown() == TransitionCallbackReturn.SUCCESS        # inactive -> finalized
    assert probe.state_label == "finalized"
    assert probe.trigger_cleanup() == TransitionCallbackReturn.FAILURE

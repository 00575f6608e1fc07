"""Footstrike: relabelling, phase restart, desired-output filtering, gait switches at a step boundary.

The robot is an ideal joint follower (each tick its joints reach the commanded position, moving at
the commanded velocity; torso fixed), so the closed loop walks kinematically and the only thing that
can make a command jump is the controller. The swing foot touches down when the step's phase
reaches a chosen value: 1.0 is a nominal impact, 0.85 an early one, 1.03 a late one. A crude impact
map goes with the touchdown: the sample that reports the contact carries post-impact joint
velocities (the gait's nominal velocity at the new step's phase: the new stance leg reverses).
"""

import copy

import numpy as np
import pytest

from hzd_core.amber3m.synthetic import make_synthetic_amber_gait, synthetic_state
from hzd_core.control import ControllerConfig, GaitTracker, HzdController, Mode
from hzd_core.hardware import RobotState

DT = 0.001


@pytest.fixture(scope="module")
def gait():
    return make_synthetic_amber_gait()


def make_controller(gait, **options):
    tracker = GaitTracker.from_gait(gait)
    return HzdController(tracker, ControllerConfig.for_tracker(tracker, **options))


def walk(controller, gait, touchdown_phases, *, start_tau=0.3, ticks=None, extra_contact=None):
    """Run the ideal follower; step i's swing foot touches at phase touchdown_phases[i]. Returns the infos."""
    q, dq = synthetic_state(gait, start_tau)
    infos = []
    right, left = gait.contact["stance_foot"], gait.contact["swing_foot"]     # contact order: [right, left]
    tau, stance, touched_before = start_tau, right, False
    ticks = ticks or int(gait.step_duration * (len(touchdown_phases) + 0.7) / DT)
    for k in range(ticks):
        now = k * DT
        step = infos[-1].steps if infos else 0
        touch_at = touchdown_phases[min(step, len(touchdown_phases) - 1)]
        touchdown = tau >= touch_at
        swing_down = touchdown or (extra_contact is not None and extra_contact(tau, step))
        contact = np.array([stance == right or swing_down, stance == left or swing_down])
        if touchdown and not touched_before:
            dq = post_impact_velocity(gait, q, new_stance=left if stance == right else right)
        touched_before = touchdown
        _, info = controller.update(RobotState(stamp=now, q=q.copy(), dq=dq.copy(), contact=contact), now)
        assert info.mode is Mode.WALKING, info.reason
        infos.append(info)
        tau, stance = info.tau, info.stance_foot
        q[3:] = info.position + DT * info.velocity
        dq[3:] = info.velocity
    return infos


def post_impact_velocity(gait, q, *, new_stance):
    """The nominal velocity of the gait at the new step's phase, in the robot's frame."""
    mirror = gait.relabel if new_stance == gait.contact["swing_foot"] else np.eye(7)
    new_phase = 0.0 if gait.phase["type"] == "time" else gait.phase_of(mirror @ q)
    _, dq_gait = synthetic_state(gait, new_phase)
    return mirror.T @ dq_gait


def impact_ticks(infos):
    return [k for k, info in enumerate(infos) if info.impact]


def largest_jump(infos, field):
    values = np.array([getattr(info, field) for info in infos])
    return np.max(np.abs(np.diff(values, axis=0)))


def test_nominal_footstrike_relabels_and_restarts_the_phase(gait):
    controller = make_controller(gait)
    infos = walk(controller, gait, [1.0, 1.0, 1.0])
    ticks = impact_ticks(infos)
    assert len(ticks) == 3
    for k in ticks:
        before, after = infos[k - 1], infos[k]
        assert before.tau >= 0.99
        assert after.stance_foot != before.stance_foot
        assert after.steps == before.steps + 1
        assert abs(after.tau) < 0.02            # periodic gait: the relabelled pre-impact state is the start
    assert [infos[k].stance_foot for k in ticks] == ["left_foot", "right_foot", "left_foot"]


@pytest.fixture(scope="module")
def timed_gait(gait):
    """The same gait with time as its phase: the ideal follower cannot feed back into the phase rate."""
    timed = copy.deepcopy(gait)
    timed.phase = {"type": "time"}
    return timed


def jump_at(infos, k, field):
    return np.max(np.abs(getattr(infos[k], field) - getattr(infos[k - 1], field)))


def test_filter_keeps_commands_continuous_across_early_and_late_impacts(timed_gait):
    touchdowns = [0.85, 1.03, 0.9]
    filtered = walk(make_controller(timed_gait), timed_gait, touchdowns, start_tau=0.0)
    unfiltered = walk(make_controller(timed_gait, filter_enabled=False), timed_gait, touchdowns, start_tau=0.0)
    for infos in (filtered, unfiltered):
        phases_at_impact = [infos[k - 1].tau for k in impact_ticks(infos)[:3]]
        np.testing.assert_allclose(phases_at_impact, touchdowns, atol=0.01)

    # nominal motion moves a joint by at most ~3 mrad per tick here
    assert largest_jump(filtered, "position") < 0.01
    # the commanded velocity changes smoothly, except at impact, where it starts from the measured
    # post-impact velocity (no derivative kick)
    impacts = impact_ticks(filtered)
    velocity_steps = [jump_at(filtered, k, "velocity") for k in range(1, len(filtered)) if k not in impacts]
    assert max(velocity_steps) < 0.5
    for k in impacts:
        np.testing.assert_allclose(filtered[k].velocity, filtered[k].state.dq[3:], atol=1e-9)
    # without the filter the early and the late impact make the commanded position jump
    early, late = impact_ticks(unfiltered)[:2]
    assert jump_at(unfiltered, early, "position") > 0.1
    assert jump_at(unfiltered, early, "position") > 30 * jump_at(filtered, early, "position")
    assert jump_at(unfiltered, late, "position") > 10 * jump_at(filtered, late, "position")


def test_filter_on_a_state_phase_gait_at_an_early_impact(gait):
    filtered = walk(make_controller(gait), gait, [0.85], ticks=400)
    unfiltered = walk(make_controller(gait, filter_enabled=False), gait, [0.85], ticks=400)
    k = impact_ticks(filtered)[0]
    assert impact_ticks(unfiltered)[0] == k
    assert jump_at(filtered, k, "position") < 0.005
    assert jump_at(unfiltered, k, "position") > 0.1


def test_filter_from_the_previous_command_is_exactly_continuous(timed_gait):
    infos = walk(make_controller(timed_gait, filter_reference="command"), timed_gait, [0.85, 1.03], start_tau=0.0)
    assert len(impact_ticks(infos)) >= 2
    for k in impact_ticks(infos):
        np.testing.assert_allclose(infos[k].position, infos[k - 1].position, atol=1e-12)


def test_filter_fades_out_over_the_blend_fraction(timed_gait):
    controller = make_controller(timed_gait, blend_fraction=0.25)
    infos = walk(controller, timed_gait, [0.85], start_tau=0.0, ticks=1000)
    k = impact_ticks(infos)[0]
    tracker = controller.tracker
    after_blend = next(info for info in infos[k:] if info.tau > infos[k].tau + 0.26)
    expected = tracker.relabel_joints.T @ tracker.desired(after_blend.tau)[0]
    np.testing.assert_allclose(after_blend.position, expected, atol=1e-12)
    during = infos[k + 5]
    assert np.max(np.abs(during.position - tracker.relabel_joints.T @ tracker.desired(during.tau)[0])) > 0.01


def test_contact_early_in_the_step_is_not_a_footstrike(gait):
    # the swing foot scuffs the ground at phase 0.3-0.35 of the first step
    infos = walk(make_controller(gait), gait, [1.0], start_tau=0.1, ticks=400,
                 extra_contact=lambda tau, step: step == 0 and 0.3 < tau < 0.35)
    assert impact_ticks(infos) == []


def test_footstrike_without_contact_signal_at_the_phase_overshoot(gait):
    infos = walk(make_controller(gait, phase_overshoot=0.05), gait, [np.inf])
    k = impact_ticks(infos)[0]
    assert infos[k - 1].tau < 1.05 <= infos[k - 1].tau + 0.01
    assert len(impact_ticks(infos)) >= 1


def test_gait_switch_takes_effect_at_the_next_footstrike(gait):
    other = copy.deepcopy(gait)
    other.alpha[3, 2:4] = [1.0, 0.7]          # a lower swing-knee lift
    new_tracker = GaitTracker.from_gait(other)

    reference = make_controller(gait)
    switching = make_controller(gait)
    q, dq = synthetic_state(gait, 0.5)
    contact = np.array([True, False])
    for k in range(50):
        now = k * DT
        state = RobotState(stamp=now, q=q, dq=dq, contact=contact)
        if k == 10:
            switching.request_gait(new_tracker)
        torque_ref, _ = reference.update(state, now)
        torque, _ = switching.update(state, now)
        np.testing.assert_array_equal(torque, torque_ref)   # mid-step: nothing changes
    assert switching.tracker is not new_tracker and switching.pending_gait is new_tracker

    infos = walk(switching, gait, [1.0], start_tau=0.9, ticks=200)
    k = impact_ticks(infos)[0]
    assert switching.tracker is new_tracker and switching.pending_gait is None
    assert switching.data.gait_switches == 1
    assert largest_jump(infos, "position") < 0.01   # the switch is filtered like any impact


def test_gait_switch_refuses_an_incompatible_gait(gait):
    other = copy.deepcopy(gait)
    other.coordinates = [name + "_other" for name in gait.coordinates]
    other.actuated = [name + "_other" for name in gait.actuated]
    other.outputs = list(other.actuated)
    with pytest.raises(ValueError, match="same coordinates"):
        make_controller(gait).request_gait(GaitTracker.from_gait(other))


def test_contact_order_follows_the_gaits_foot_names(timed_gait):
    """A robot whose feet have other names (Atalante's soles): contact is [stance, swing] of the gait."""
    soles = copy.deepcopy(timed_gait)
    soles.contact = {"stance_foot": "right_sole", "swing_foot": "left_sole", "type": "flat_foot"}
    infos = walk(make_controller(soles), soles, [0.85], start_tau=0.0, ticks=700)
    k = impact_ticks(infos)[0]
    assert infos[k - 1].tau == pytest.approx(0.85, abs=0.01)        # by contact, not the 1.05 fallback
    assert infos[k].stance_foot == "left_sole"


def test_in_double_support_only_the_phase_ends_a_step(timed_gait):
    """Both feet down all along (standing, flat feet): no touchdown edge, so footstrike at 1 + overshoot."""
    infos = walk(make_controller(timed_gait), timed_gait, [np.inf], start_tau=0.0, ticks=1500,
                 extra_contact=lambda tau, step: True)
    ticks = impact_ticks(infos)
    assert len(ticks) >= 2
    for k in ticks:
        assert infos[k - 1].tau == pytest.approx(1.05, abs=0.002)

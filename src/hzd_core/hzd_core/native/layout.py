"""ctypes mirrors of ``hzd_tick.h``'s structs (the one place they are written in Python).

``hzd_core.native.library()`` checks every mirror's size against the compiled library's
``hzd_layout_sizes`` before anything uses them, so a header change without its mirror fails loudly
at load time instead of corrupting memory.
"""

from __future__ import annotations

import ctypes

MAX_COORDINATES = 32
MAX_JOINTS = 16
MAX_FEET = 4
MAX_COEFFICIENTS = 16
MAX_NODES = 256
MAX_FINITE_FIELDS = 64
REASON_SIZE = 192
HEADER_SIZE = 18
PHASES = 4

OK, TRUNCATED, MALFORMED, CHECKSUM = 0, 1, 2, 3
ERROR_NONFINITE_COMMAND, ERROR_TORQUE_SHAPE, ERROR_SOCKET, ERROR_NOT_CONFIGURED = -1, -2, -3, -4
FIELD_I32, FIELD_F32, FIELD_F64 = 0, 1, 2
MODE_WAITING, MODE_WALKING, MODE_DAMPING = 0, 1, 2
STANCE_RIGHT, STANCE_LEFT, STANCE_AUTO = 0, 1, 2

_double, _int32, _uint8, _uint16, _uint32, _uint64, _int64 = (
    ctypes.c_double, ctypes.c_int32, ctypes.c_uint8, ctypes.c_uint16, ctypes.c_uint32, ctypes.c_uint64, ctypes.c_int64)


class Field(ctypes.Structure):
    _fields_ = [("offset", _int32), ("type", _int32), ("scale", _double)]


class Protocol(ctypes.Structure):
    _fields_ = [
        ("magic", _uint8 * 4), ("version", _int32), ("state_size", _int32), ("command_size", _int32),
        ("coordinates", _int32), ("q", Field * MAX_COORDINATES), ("dq", Field * MAX_COORDINATES),
        ("finite_count", _int32), ("finite", Field * MAX_FINITE_FIELDS),
        ("contact_offset", _int32), ("feet", _int32), ("status_offset", _int32), ("fault_mask", _int32),
        ("nonce_offset", _int32), ("echo_nonce_offset", _int32), ("echo_sequence_offset", _int32),
        ("joints", _int32), ("flags_offset", _int32), ("mode_offset", _int32), ("mode_value", _int32),
        ("state_sequence_offset", _int32), ("session_offset", _int32), ("boot_echo_offset", _int32),
        ("setpoint_offset", _int32), ("setpoint_is_torque", _int32),
        ("torque_limit", _double * MAX_JOINTS), ("torque_per_amp", _double * MAX_JOINTS),
        ("max_current", _double * MAX_JOINTS), ("current_rate_limit", _double), ("state_timeout", _double),
    ]


class State(ctypes.Structure):
    _fields_ = [
        ("stamp", _double), ("q", _double * MAX_COORDINATES), ("dq", _double * MAX_COORDINATES),
        ("contact", _uint8 * MAX_FEET), ("sequence", _uint32), ("status", _uint32), ("status_bits", _uint32),
        ("nonce", _uint32), ("echo_nonce", _uint32), ("echo_sequence", _uint32), ("answered", _int32),
        ("peer_timestamp_us", _uint64),
    ]


DRIVER_COUNTER_NAMES = (
    "received", "sent", "dropped_malformed", "dropped_checksum", "dropped_out_of_order", "dropped_foreign",
    "timeouts", "dropped_truncated", "resyncs", "resequenced", "dropped_stale", "dropped_unauthenticated",
    "send_errors", "superseded",
    "dropped_commands_inactive", "nonfinite_commands", "watchdog_commands", "unanswered_commands",
)


class DriverCounters(ctypes.Structure):
    _fields_ = [(name, _uint64) for name in DRIVER_COUNTER_NAMES]


class Driver(ctypes.Structure):
    _fields_ = [
        ("protocol", Protocol), ("fd", _int32), ("peer_address", _uint32), ("peer_port", _uint16),
        ("active", _int32), ("has_state", _int32), ("state", State),
        ("has_peer", _int32), ("peer_nonce", _uint32), ("last_sequence", _uint32), ("answered", _int32),
        ("last_echo", _uint32), ("stale_in_a_row", _int32), ("old_in_a_row", _int32),
        ("has_candidate", _int32), ("candidate_nonce", _uint32), ("candidate_sequence", _uint32),
        ("session", _uint32), ("has_sent", _int32), ("command_sequence", _uint32),
        ("last_current", _double * MAX_JOINTS), ("last_torque", _double * MAX_JOINTS), ("last_enabled", _int32),
        ("counters", DriverCounters), ("last_errno", _int32), ("clock_override", _double),
    ]


class Gait(ctypes.Structure):
    _fields_ = [
        ("coordinates", _int32), ("joints", _int32), ("coefficients", _int32),
        ("joint_index", _int32 * MAX_JOINTS),
        ("relabel", _double * (MAX_COORDINATES * MAX_COORDINATES)),
        ("relabel_joints", _double * (MAX_JOINTS * MAX_JOINTS)),
        ("phase_is_time", _int32), ("phase_coefficients", _double * MAX_COORDINATES),
        ("theta_plus", _double), ("theta_span", _double), ("step_duration", _double),
        ("polynomial", _double * (2 * MAX_JOINTS * MAX_COEFFICIENTS)),
        ("nodes", _int32), ("node_phase", _double * MAX_NODES), ("node_torque", _double * (MAX_NODES * MAX_JOINTS)),
        ("stance_contact", _int32), ("swing_contact", _int32),
    ]


class Config(ctypes.Structure):
    _fields_ = [
        ("kp", _double * MAX_JOINTS), ("kd", _double * MAX_JOINTS), ("torque_limit", _double * MAX_JOINTS),
        ("kd_damping", _double * MAX_JOINTS),
        ("safety_count", _int32), ("safety_index", _int32 * MAX_COORDINATES),
        ("safety_low", _double * MAX_COORDINATES), ("safety_high", _double * MAX_COORDINATES),
        ("safety_names", (ctypes.c_char * 32) * MAX_COORDINATES),
        ("feedforward", _int32), ("filter_enabled", _int32), ("filter_reference_command", _int32),
        ("check_status", _int32), ("initial_stance", _int32), ("feet", _int32),
        ("stale_timeout", _double), ("blend_fraction", _double), ("startup_blend_time", _double),
        ("contact_min_phase", _double), ("phase_overshoot", _double), ("min_step_fraction", _double),
    ]


class Offset(ctypes.Structure):
    _fields_ = [("active", _int32), ("clock_is_phase", _int32), ("position", _double * MAX_JOINTS),
                ("slope", _double * MAX_JOINTS), ("start", _double), ("span", _double)]


class Info(ctypes.Structure):
    _fields_ = [
        ("stamp", _double), ("mode", _int32), ("impact", _int32), ("tau", _double), ("steps", _int32),
        ("mirrored", _int32), ("has_state", _int32), ("position", _double * MAX_JOINTS),
        ("velocity", _double * MAX_JOINTS), ("torque", _double * MAX_JOINTS),
    ]


class Controller(ctypes.Structure):
    _fields_ = [
        ("config", Config), ("gaits", Gait * 2), ("current", _int32), ("pending", _int32),
        ("mode", _int32), ("reason", ctypes.c_char * REASON_SIZE), ("mirrored", _int32), ("step_start", _double),
        ("steps", _int32), ("gait_switches", _int32), ("offset", Offset), ("swing_contact_before", _int32),
        ("tau", _double), ("last_impact_phase", _double), ("has_last_command", _int32),
        ("last_position", _double * MAX_JOINTS), ("last_velocity", _double * MAX_JOINTS),
        ("reset_requested", _int32), ("fault_requested", _int32), ("fault_reason", ctypes.c_char * REASON_SIZE),
    ]


class TickContext(ctypes.Structure):
    _fields_ = [
        ("driver", ctypes.POINTER(Driver)), ("controller", ctypes.POINTER(Controller)),
        ("period", _double), ("state_wait", _double), ("state_waits", _uint64), ("state_waits_answered", _uint64),
        ("ring_header", ctypes.POINTER(_uint64)), ("ring_records", ctypes.POINTER(_double)),
        ("ring_capacity", _int64), ("ring_width", _int32),
        ("torque", _double * MAX_JOINTS), ("info", Info), ("phase_seconds", _double * PHASES),
        ("last_error", _int32), ("error_text", ctypes.c_char * REASON_SIZE),
    ]


MIRRORS = (Protocol, State, DriverCounters, Driver, Gait, Config, Offset, Info, Controller, TickContext)
"""In ``hzd_layout_sizes``'s order."""

"""Which hardware interface drives which robot: the one place that knows the drivers' constructors.

Used by the control process (``loop_process``), tests and benchmarks; ROS-free.
"""

from __future__ import annotations

from hzd_controller.steady_hardware import SteadyHardware
from hzd_core.gait import Gait

HARDWARE_KINDS = ("amber_udp", "atalante_udp", "steady")


def make_hardware(kind: str, gait: Gait, *, board_host: str, board_port: int, local_port: int,
                  state_timeout: float | None = None, model_file: str | None = None):
    """The robot to drive. ``state_timeout``: the driver's stale-state limit (give the controller's own,
    so that driver and controller agree on when a state is too old to drive from); ``model_file``: the
    controller's robot model (AMBER's transmission and limits), default the gait's."""
    if kind == "amber_udp":
        from amber_driver.hardware import DEFAULT_STATE_TIMEOUT, AmberUdpHardware  # lazily: only this kind

        return AmberUdpHardware(board_host=board_host, board_port=board_port, local_port=local_port,
                                model_file=model_file or gait.model_file,
                                state_timeout=state_timeout or DEFAULT_STATE_TIMEOUT)
    if kind == "atalante_udp":
        from atalante_driver.hardware import AtalanteHardware

        return AtalanteHardware(bridge_host=board_host, bridge_port=board_port, local_port=local_port,
                                model=exoskeleton_model(gait), state_timeout=state_timeout)
    if kind == "steady":
        return SteadyHardware.from_gait(gait)
    raise ValueError(f"unknown hardware {kind!r}; expected one of {HARDWARE_KINDS}")


def exoskeleton_model(gait: Gait):
    """The Atalante model (with the gait's wearer, if any) an exoskeleton gait was planned for."""
    from hzd_core.models.atalante import build_model
    from hzd_core.trajopt.atalante_planning import subject_from_request

    return build_model(subject_from_request((gait.targets or {}).get("subject")))


def robot_settings(gait: Gait) -> dict:
    """Controller settings that depend on the robot rather than on the user's parameters.

    AMBER's model file has one torque limit and its feet in the default order; the exoskeleton has
    per-joint limits and sole contact frames.
    """
    if gait.robot != "atalante":
        return {}
    model = exoskeleton_model(gait)
    return {"torque_limit": model.actuator_array("torque"), "foot_order": ("right_sole", "left_sole")}


def check_names(hardware, gait: Gait) -> None:
    """The hardware must speak the gait's coordinates and joints, in the same order."""
    if list(hardware.coordinate_names) != list(gait.coordinates) or list(hardware.joint_names) != list(gait.actuated):
        raise ValueError(
            f"hardware coordinates {hardware.coordinate_names} / joints {hardware.joint_names} do not match the "
            f"gait's {gait.coordinates} / {gait.actuated}"
        )

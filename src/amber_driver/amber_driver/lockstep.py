"""AMBER's driver and simulated board as a pair for the lockstep network channel of
``hzd_core.evaluation.network`` (registered in the ``hzd_protocol_pairs`` entry-point group)."""

from __future__ import annotations

from amber_driver.hardware import DEFAULT_BOARD_PORT, AmberUdpHardware
from amber_driver.sim_board import SimBoard


def protocol_pair(board_sim, *, engine, clock, state_timeout, driver_address):
    """(driver hardware, simulated board, the board's address) around ``board_sim``."""
    board_address = ("127.0.0.1", DEFAULT_BOARD_PORT)
    hardware = AmberUdpHardware(board_host=board_address[0], board_port=board_address[1],
                                local_host=driver_address[0], local_port=driver_address[1], clock=clock,
                                **({"state_timeout": state_timeout} if state_timeout else {}))
    board = SimBoard(board_sim, board_host=board_address[0], board_port=board_address[1],
                     driver_host=driver_address[0], driver_port=driver_address[1], hold_until_enabled=False)
    return hardware, board, board_address

"""Starting a node of the stack the same way everywhere: ``--help``, one-line errors, autostart, cleanup.

An operator's mistake at the command line (an override rcl cannot parse, a params file that is missing
or not YAML, a value a parameter does not allow, a name no parameter has) ends the process with exit
status 2 and one line that names what to fix, never an rclpy traceback.
"""

from __future__ import annotations

import re
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.utilities import remove_ros_args

from hzd_ros.parameters import usage
from hzd_ros.spinning import spin_until_shutdown

USAGE_ERROR = 2


def wants_help(args) -> bool:
    argv = list(sys.argv if args is None else args)
    try:
        return bool({"-h", "--help"} & set(remove_ros_args(argv)[1:]))
    except _rclpy.RCLError as error:
        raise ValueError(command_line_error(error)) from None


def help_text(program: str, summary: str, specs) -> str:
    return (f"{program}: {summary}\n\nusage: {program} [--ros-args -p NAME:=VALUE ... "
            f"--params-file FILE]\n\nparameters:\n{usage(specs)}\n")


def command_line_error(error: Exception) -> str:
    """rcl's refusal of the command line, without its source locations and wrapper text."""
    text = " ".join(str(error).split())
    text = re.sub(r"^(failed to initialize rcl|Failed to parse ROS arguments): ", "", text)
    text = re.sub(r",? at /\S+:\d+", "", text)
    text = text.replace(" Error: error not set", "").strip().rstrip(".,")
    params_file = re.search(r"params file: '--params-file ([^']*)'\.? ?(?:Error: )?(.*)", text)
    if params_file:
        path, reason = params_file.groups()
        return f"params file {path}: {reason or 'cannot be read'}"
    rule = re.search(r"override rule: '-p ([^:=']*):=?(.*)'", text)
    if rule:
        name, value = rule.groups()
        if not value:
            return f"parameter {name}: no value given (write -p {name}:=VALUE; an empty string is -p {name}:=\"''\")"
        return f"parameter {name}: cannot parse {value!r} ({text})"
    return text


def init_ros(args=None) -> None:
    """``rclpy.init`` that raises ValueError (one line) for a command line rcl refuses."""
    try:
        rclpy.init(args=args)
    except _rclpy.RCLError as error:
        raise ValueError(command_line_error(error)) from None


def run_node(program: str, make_node, *, summary: str, specs, args=None, start=None, make_executor=None,
             stop=None) -> int:
    """A node's ``main``: ``--help``; the node made, then ``start(node)``; spin (on ``make_executor(node)``
    when given) until SIGINT; then ``stop(node)`` (default ``node.stop()``). Exit status 2 and one line for
    a bad command line, parameter, file or socket."""
    node = None
    try:
        if wants_help(args):
            print(help_text(program, summary, specs), end="")
            return 0
        init_ros(args)
        node = make_node()
        if start is not None:
            start(node)
        executor = make_executor(node) if make_executor is not None else None
        if executor is not None:
            executor.add_node(node)
        spin_until_shutdown(node, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass                                     # stopped before the spin began
    except (ValueError, OSError) as error:       # bad parameters, files, sockets: say so, exit non-zero
        print(f"{program}: {error}", file=sys.stderr, flush=True)
        return USAGE_ERROR
    finally:
        if node is not None:
            (stop or type(node).stop)(node)
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def run_managed_node(program: str, make_node, *, summary: str, specs, args=None) -> int:
    """A managed node's ``main``: :func:`run_node`, configured and activated at start when its
    ``autostart`` parameter says so (a failed transition: exit 2 with the reason); :meth:`stop` at the
    end disables the drives and releases what configure acquired."""
    return run_node(program, make_node, summary=summary, specs=specs, args=args, start=autostart_if_asked)


def autostart_if_asked(node) -> None:
    if node.parameters.get("autostart"):
        autostart(node)


def autostart(node) -> None:
    for trigger in (node.trigger_configure, node.trigger_activate):
        if trigger() != TransitionCallbackReturn.SUCCESS:
            raise ValueError(f"{trigger.__name__.removeprefix('trigger_')} failed: "
                             f"{node.last_transition_error or 'see the log above'}")

"""hzd-launch: run one of the stack's ROS 2 YAML launch files where ``ros2 launch`` is not installed.

    hzd-launch amber_sim.launch.yaml gait_file:=gait.yaml [terrain:=rough:0.01:1 ...]
    hzd-launch path/to/my.launch.yaml --list        # the processes it would start, then exit

A file name without a folder is looked up in ``share/hzd_bringup/launch``. Every process of the file is
started (each with its output in ``--log-dir``), then the command waits until Ctrl-C or until one of
them exits, and stops them all (SIGINT, then SIGKILL), last started first. Exit status 2 for a file or
argument it cannot run, 1 when a process ended on its own, 0 after Ctrl-C.
"""

from __future__ import annotations

import argparse
import shlex
import signal
import sys
import time
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

from hzd_bringup.launch_files import LaunchFileError, load
from hzd_bringup.processes import ProcessGroup

USAGE_ERROR = 2


def launch_file(name: str) -> Path:
    path = Path(name)
    if path.exists() or path.parent != Path("."):
        return path
    try:
        return Path(get_package_share_directory("hzd_bringup")) / "launch" / name
    except PackageNotFoundError:
        return path


def parse_arguments(argv):
    parser = argparse.ArgumentParser(prog="hzd-launch", description=__doc__.split("\n\n")[0])
    parser.add_argument("file", help="launch file (a path, or a file name in share/hzd_bringup/launch)")
    parser.add_argument("arguments", nargs="*", metavar="NAME:=VALUE", help="launch arguments")
    parser.add_argument("--list", action="store_true", help="print the processes and exit")
    parser.add_argument("--log-dir", type=Path, default=Path("out/launch"), help="where each process's output goes")
    args = parser.parse_args(argv)
    values = {}
    for item in args.arguments:
        name, separator, value = item.partition(":=")
        if not separator or not name:
            parser.error(f"argument {item!r} is not NAME:=VALUE")
        values[name] = value
    return args, values


def main(argv=None) -> int:
    args, values = parse_arguments(sys.argv[1:] if argv is None else argv)
    try:
        processes = load(launch_file(args.file), values)
        commands = [(process.label, process.argv()) for process in processes]
    except LaunchFileError as error:
        print(f"hzd-launch: {error}", file=sys.stderr)
        return USAGE_ERROR
    if args.list:
        for label, command in commands:
            print(f"{label}: {shlex.join(command)}")
        return 0
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    group = ProcessGroup(args.log_dir)
    ended = None
    try:
        for label, command in commands:
            group.start(label, command)
            print(f"hzd-launch: started {label} (output in {args.log_dir / label}.log)", flush=True)
        while ended is None:
            time.sleep(0.2)
            ended = next((p for p in group.processes if not p.running), None)
        print(f"hzd-launch: {ended.name} exited with {ended.popen.returncode}; stopping the others", flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        codes = group.stop_all()
    print(f"hzd-launch: stopped {codes}", flush=True)
    return 1 if ended is not None else 0


if __name__ == "__main__":
    sys.exit(main())

"""hzd-library: build a gait library over a grid (speeds x weights x subjects), in parallel.

    hzd-library --out gaits/library --speeds 0.4 0.5 0.6 --weights 1:0 1:1 0:1 --workers 2
    hzd-library --out gaits/library --speeds 0.4 0.6 --weights 1:1 --ray-address auto   # a Ray cluster

Resumable (existing gait files are skipped), each gait written atomically, failures recorded in
OUT/failures.json and never fatal (exit status 0; 1 only if every planned cell failed, 2 for bad
arguments, 3 when --ray-address is given but Ray is not installed).
"""

from __future__ import annotations

import argparse
import json
import sys

from hzd_core.robots import DEFAULT_ROBOT


def _weights(text: str) -> tuple[float, float]:
    try:
        w1, w2 = (float(v) for v in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"weights must be W1:W2 (e.g. 1:0.5), got {text!r}") from None
    if w1 < 0 or w2 < 0 or (w1 == 0 and w2 == 0):
        raise argparse.ArgumentTypeError(f"weights must be >= 0 and not both 0, got {text!r}")
    return w1, w2


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hzd-library", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="library folder (gait files, library.json, failures.json)")
    parser.add_argument("--robot", default=DEFAULT_ROBOT)
    parser.add_argument("--speeds", type=float, nargs="+", default=None, help="m/s (default: free speed)")
    parser.add_argument("--weights", type=_weights, nargs="+", default=[(1.0, 1.0)], help="W1:W2 pairs")
    parser.add_argument("--subjects", type=int, default=0,
                        help="number of random exoskeleton wearers (Atalante; 0: none)")
    parser.add_argument("--subject-seed", type=int, default=0)
    parser.add_argument("--num-nodes", type=int, default=None)
    parser.add_argument("--time-limit", type=float, default=60.0, help="solver seconds per gait")
    parser.add_argument("--workers", type=int, default=1, help="local processes")
    parser.add_argument("--ray-address", default=None, help="run on this Ray cluster ('auto', 'ray://host:10001')")
    parser.add_argument("--no-retry-failed", action="store_true", help="skip cells recorded in failures.json")
    parser.add_argument("--json", default=None, help="write the summary here too")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from hzd_core.evaluation.library import build_library, grid

    if args.workers < 1:
        print("hzd-library: --workers must be >= 1", file=sys.stderr)
        return 2
    subjects, subject_indices = None, [None]
    if args.subjects:
        from dataclasses import asdict

        from hzd_core.human import random_subjects

        subjects = [asdict(s) for s in random_subjects(args.subjects, args.subject_seed)]
        subject_indices = list(range(args.subjects))
    cells = grid(robot=args.robot, speeds=args.speeds or [None], weights=args.weights, subjects=subject_indices,
                 num_nodes=args.num_nodes, time_limit=args.time_limit)
    try:
        summary = build_library(cells, args.out, workers=args.workers, ray_address=args.ray_address,
                                subjects=subjects, retry_failed=not args.no_retry_failed)
    except RuntimeError as error:
        print(f"hzd-library: {error}", file=sys.stderr)
        return 3
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(summary, handle, indent=1)
    attempted = summary["planned"] + summary["failed"]
    return 1 if attempted and summary["planned"] == 0 else 0


if __name__ == "__main__":
    sys.exit(main())

"""An env's report from its committed slices: ``python -m experiments.assemble --env navigation
--slices results/navigation/slices/* --out results/navigation`` (see icwm_mj.sweep.assemble)."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.assemble", description=__doc__)
    ap.add_argument("--env", required=True, choices=("navigation", "give_way", "two_door"))
    ap.add_argument("--slices", nargs="+", required=True, type=Path,
                    help="slice folders (OUT/ENV/PROFILE/slices/NAME, or their committed copies)")
    ap.add_argument("--out", required=True, type=Path, help="where results.parquet, figures/ and report.md go")
    args = ap.parse_args(argv)
    from icwm_mj.sweep.assemble import AssembleError, assemble

    command = "python -m experiments.assemble " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    try:
        report = assemble(args.slices, args.out, args.env, command)
    except AssembleError as err:
        print(f"experiments.assemble: {err}", file=sys.stderr)
        return 2
    print(f"[assemble] report: {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

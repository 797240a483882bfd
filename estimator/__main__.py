"""Command line: ``quadimpact-estimate run LOG.csv --out F.csv [--plot F.png]``.

Exit status: 0 on success; 2 when the log is missing, unreadable or malformed (the message
names the line and column, see ``estimator.logs``) or the arguments are wrong; 1 on any other
error (e.g. no shipped model). On an error no output file is written.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from estimator.logs import LogFormatError, run_log


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="quadimpact-estimate",
        description="Sensor-free foot impact estimation (ANN + UKF on motor currents).",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    run = commands.add_parser(
        "run",
        help="run the estimator over a CSV robot log",
        description="Run the impact estimator over a CSV robot log (format: estimator.logs) "
        "and write the per-tick estimates as CSV.",
    )
    run.add_argument("log", type=Path, metavar="LOG.csv", help="input robot log")
    run.add_argument("--out", type=Path, required=True, metavar="F.csv", help="output CSV")
    run.add_argument("--plot", type=Path, metavar="F.png",
                     help="also plot torques and forces (needs matplotlib)")
    run.add_argument("--preset", choices=["calibrated", "paper"], default="calibrated",
                     help="filter parameters: calibrated for the model, or the paper's Table I")
    run.add_argument("--model", choices=["auto", "body", "extended", "paper"], default="auto",
                     help="shipped no-load torque model (auto: body if the log has the IMU "
                     "columns, else extended)")
    run.add_argument("--mode", choices=["continuous", "swing"], default="continuous",
                     help="continuous: filter through the whole log; swing: the log is one "
                     "swing, each leg stops at its first detection")
    run.add_argument("--dt", type=_positive, metavar="SECONDS",
                     help="control period (default: the log's median time step)")
    return parser


def _run(args: argparse.Namespace) -> int:
    try:
        result = run_log(
            args.log, args.out, plot=args.plot, preset=args.preset, model=args.model,
            mode=args.mode, dt=args.dt,
        )
    except LogFormatError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        if not args.log.is_file():
            print(f"error: cannot read the log {args.log}: {err.strerror or err}", file=sys.stderr)
            return 2
        print(f"error: {err}", file=sys.stderr)
        return 1
    except (ValueError, RuntimeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    written = f"wrote {args.out}" + (f" and {args.plot}" if args.plot else "")
    print(f"{result.summary()}; {written}")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        status = _run(args)
    for warning in caught:
        print(f"warning: {warning.message}", file=sys.stderr)
    return status


if __name__ == "__main__":
    sys.exit(main())

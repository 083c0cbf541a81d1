"""`uda-ros`: the one command-line entry point (docs/CONTRACT.md section 3).

Each subcommand lives in its own module `uda_ros.cli.<name>` exposing HELP, add_arguments(parser)
and run(args) -> int. Modules import their heavy dependencies (torch, open3d) inside run(), so
`uda-ros --help` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import signal
import sys
import threading

from uda_ros.errors import InputError

SUBCOMMANDS = ("sim", "scannet2bag", "pretrain", "adapt", "graph", "table", "tables", "info", "export-onnx")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uda-ros",
        description="Instance-guided unsupervised domain adaptation of semantic segmentation.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in SUBCOMMANDS:
        module = importlib.import_module(f"uda_ros.cli.{name.replace('-', '_')}")
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like SIGINT's KeyboardInterrupt so that every temporary output is removed on the way out."""


def _terminate(signum, frame) -> None:
    raise Terminated()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format=f"uda-ros {args.command}: %(levelname)s: %(message)s")
    # SIGTERM (kill, systemd, a container stop) ends the command as Ctrl-C does: the partial output of
    # an atomic write is removed, nothing half-written is left. Only in the main thread (not under a test
    # runner's worker thread), and the previous handler is restored afterwards.
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return int(args._run(args) or 0)
    except InputError as exc:
        print(f"uda-ros {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except Terminated:
        print(f"uda-ros {args.command}: terminated", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print(f"uda-ros {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())

"""Entry point of the ``brdflab`` program.

Each command module defines ``register(subparsers)`` which adds its parser and sets
``func=run``; ``run(args)`` returns a JSON-able dict (printed with ``--json``) and
prints its human-readable lines through :func:`app.cli.output.say`.
User errors (:class:`core.errors.BrdflabError`, bad options) end in one line on
stderr and exit status 2; nothing prints a traceback for them.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from core.errors import BrdflabError

from .output import Output

# Command modules, in the order ``brdflab --help`` lists them.
COMMANDS = (
    "gui",
    "info",
    "synth",
    "import_nbrdf",
    "corpus",
    "compare",
    "render",
    "analyze",
    "plan",
    "evaluate",
    "calibrate",
    "scan",
    "rebin",
    "reconstruct",
    "export",
    "sim",
    "device",
)


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line, not a usage block."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="brdflab", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=_version())
    # Also accepted before the command; SUPPRESS keeps the command's own default.
    parser.add_argument(
        "--json", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS
    )
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")
    for name in COMMANDS:
        module = importlib.import_module(f"app.cli.cmd_{name}")
        cmd = module.register(sub)
        # SUPPRESS on both parsers: a subparser default would undo a --json given before it.
        cmd.add_argument(
            "--json",
            action="store_true",
            default=argparse.SUPPRESS,
            help="machine-readable output on stdout",
        )
    return parser


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("brdflab")
    except PackageNotFoundError:
        return "unknown"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        parser = build_parser()  # imports every command: seconds on a loaded machine
    except KeyboardInterrupt:
        print("brdflab: interrupted", file=sys.stderr)
        return 130
    if not argv:
        argv = ["gui"]
    try:
        args = parser.parse_args(argv)
    except SystemExit as done:  # usage errors, --help, --version: a status, not an exception
        return int(done.code or 0)
    out = Output(json_mode=getattr(args, "json", False))
    try:
        result = args.func(args, out)
    except BrdflabError as err:
        return out.fail(str(err))
    except MemoryError:
        return out.fail("not enough memory for this request (try smaller sizes)")
    except KeyboardInterrupt:
        return out.fail("interrupted", status=130)
    except OSError as err:
        # Files the user named: missing, unreadable, disk full. One line, no traceback.
        where = f"{err.filename}: " if err.filename else ""
        return out.fail(f"{where}{err.strerror or err}")
    try:
        out.finish(result)
    except BrokenPipeError:
        # The reader (e.g. `| head`) left; that is not an error of ours.
        sys.stderr.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""rins-host: subcommand dispatch only.

Each subcommand is a module in ``host_tools.commands`` that defines

    NAME: str                     the subcommand's name
    HELP: str                     one line for ``rins-host --help``
    def add_arguments(parser)     fill its argparse parser (with examples in the epilog)
    def run(args) -> int          do the work, return the exit status

Modules are found by name, so adding a subcommand never edits this file.
A rins-host process whose command line names no ``.mf4`` file never imports asammdf
(``commands.prepare_process_imports``).
A user's mistake raises ``UsageError`` (exit 2) or ``CommandError`` (exit 1): one line
on stderr, never a traceback; argparse's own errors are one line too
(``host_tools.arguments.OneLineParser``). Any other exception is a bug: it is reported
in one line as an internal error (exit 1); ``RINS_TRACEBACK=1`` shows its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import signal
import sys

from host_tools import commands
from host_tools.arguments import OneLineParser
from host_tools.exceptions import CommandError, UsageError


def _command_modules(only: str | None = None):
    """The subcommand modules; only the one named ``only`` when there is such a module (so
    ``rins-host decode ...`` does not import what ``run`` or ``demo`` need)."""
    names = [info.name for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda i: i.name)
             if not info.name.startswith("_")]
    for name in ([only] if only in names else names):
        yield importlib.import_module(f"{commands.__name__}.{name}")


class _VersionAction(argparse.Action):
    """``--version``: the installed package's version, looked up only when asked for
    (importlib.metadata costs about 20 ms of every rins-host start-up otherwise)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0,
                         help=help or "show the program's version number and exit")

    def __call__(self, parser, namespace, values, option_string=None):
        from importlib import metadata

        try:
            version = metadata.version("rins-gimbal-can")
        except metadata.PackageNotFoundError:     # run from a source tree that is not installed
            version = "unknown (not installed)"
        print(f"rins-host {version}")    # on stdout, as argparse's own version action prints it
        parser.exit()


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser of every subcommand, or of ``command`` alone when it names one."""
    parser = OneLineParser(
        prog="rins-host",
        description="Bench host tools for a dual-axis RINS gimbal controller on CAN.",
    )
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in _command_modules(command):
        p = sub.add_parser(
            module.NAME,
            help=module.HELP,
            description=module.HELP,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        module.add_arguments(p)
        p.set_defaults(_run=module.run, _parser=p)
    return parser


def main(argv: list[str] | None = None) -> int:
    if argv is None:                     # a rins-host process (not a call from Python)
        argv = sys.argv[1:]
        commands.prepare_process_imports(argv)
    argv = list(argv)
    parser = build_parser(argv[0] if argv else None)
    try:
        args, unknown = parser.parse_known_args(argv)
        if unknown:   # named by the subcommand that did not take them, pointing at its --help
            args._parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    except SystemExit as exc:       # --help, --version, or argparse's one-line error
        return exc.code if isinstance(exc.code, int) else 0
    try:
        return int(args._run(args) or 0)
    except UsageError as exc:
        print(f"rins-host {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except CommandError as exc:
        print(f"rins-host {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print(f"rins-host {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return _closed_pipe()
    except Exception as exc:  # noqa: BLE001 - the last resort of the promise: one line, never a traceback
        if os.environ.get("RINS_TRACEBACK"):
            raise
        where = f"{type(exc).__name__}: {str(exc).splitlines()[0]}" if str(exc) else type(exc).__name__
        print(f"rins-host {args.command}: internal error ({where}); please report it "
              "(RINS_TRACEBACK=1 shows where)", file=sys.stderr)
        return 1


def _closed_pipe() -> int:
    """The reader of stdout went away (``rins-host inspect LOG | head``): end quietly, 128 + SIGPIPE.

    stdout is pointed at /dev/null so that the interpreter's final flush does not fail again.
    """
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    return 128 + signal.SIGPIPE


if __name__ == "__main__":
    sys.exit(main())

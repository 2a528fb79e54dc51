"""The ``dfnet`` console script: discovers every ``dfnet.cli`` module that defines ``COMMANDS``.

A command module holds option dataclasses and thin ``run`` functions that call the library; the
library itself is imported inside ``run`` so ``dfnet --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys
from collections.abc import Callable
from dataclasses import dataclass

import dfnet.cli as cli_pkg
from dfnet.cli.args import add_dataclass_arguments, dataclass_from_namespace
from dfnet.errors import DfnetError


@dataclass(frozen=True)
class Command:
    path: tuple[str, ...]
    """Subcommand words, e.g. ('nerf', 'train')."""
    options: type
    """Frozen dataclass of the options."""
    run: Callable[[object], int | None]
    """Called with the parsed options; returns an exit code (None means 0)."""
    help: str = ""


def discover_commands() -> list[Command]:
    commands: list[Command] = []
    for mod in sorted(pkgutil.iter_modules(cli_pkg.__path__), key=lambda m: m.name):
        if mod.name in {"main", "args"}:
            continue
        module = importlib.import_module(f"dfnet.cli.{mod.name}")
        commands.extend(getattr(module, "COMMANDS", []))
    return commands


def build_parser(commands: list[Command]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dfnet", description="DFNet camera relocalization.")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    subs = {(): parser.add_subparsers(dest="cmd0", metavar="COMMAND", required=True)}
    groups: dict[tuple[str, ...], argparse.ArgumentParser] = {}
    for cmd in sorted(commands, key=lambda c: c.path):
        for depth in range(1, len(cmd.path)):
            prefix = cmd.path[:depth]
            if prefix not in groups:
                p = subs[prefix[:-1]].add_parser(prefix[-1], help=f"{' '.join(prefix)} commands")
                groups[prefix] = p
                subs[prefix] = p.add_subparsers(dest=f"cmd{depth}", metavar="COMMAND", required=True)
        leaf = subs[cmd.path[:-1]].add_parser(cmd.path[-1], help=cmd.help, description=cmd.help)
        add_dataclass_arguments(leaf, cmd.options)
        leaf.set_defaults(_command=cmd)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser(discover_commands())
    ns = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if ns.verbose else logging.INFO, format="%(message)s")
    cmd: Command = ns._command
    try:
        code = cmd.run(dataclass_from_namespace(cmd.options, ns))
    except DfnetError as e:
        print(f"dfnet {' '.join(cmd.path)}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())

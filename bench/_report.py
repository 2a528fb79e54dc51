"""Write one benchmark's markdown section into docs/benchmarks.md (between its markers) and its JSON."""

from __future__ import annotations

import argparse
import json
import platform
import re
import shlex
from pathlib import Path

import torch

from dfnet.atomic import atomic_write_json, atomic_write_text

ROOT = Path(__file__).resolve().parents[1]


def command_line(module: str, argv: list[str], drop: tuple[str, ...] = ()) -> str:
    """``python -m MODULE ARGS`` as typed, without the options in ``drop`` and their values (notes printed
    beside the command). An argument holding a single quote is shown in double quotes (easier to read)."""
    args, skip = [], False
    for x in argv:
        if skip:
            skip = False
        elif x in drop:
            skip = True
        elif not x.startswith(tuple(f"{d}=" for d in drop)):
            args.append(x)
    return " ".join(["python", "-m", module, *map(_quoted, args)])


def _quoted(arg: str) -> str:
    if "'" in arg and not any(c in arg for c in '"$`\\'):
        return f'"{arg}"'
    return shlex.quote(arg)


def machine() -> str:
    if torch.cuda.is_available():
        return torch.cuda.get_device_name(0)
    return f"{platform.processor() or platform.machine()}, {torch.get_num_threads()} CPU threads"


def results_path(section: str) -> Path:
    """docs/bench-SECTION.json: the results behind a section of docs/benchmarks.md."""
    return ROOT / "docs" / f"bench-{section}.json"


def add_section_args(ap: argparse.ArgumentParser, default: str) -> None:
    """``--section`` (which section, and bench-SECTION.json, to write) and ``--title`` (for its heading)."""
    ap.add_argument("--section", default=default, help="docs section (and bench-SECTION.json) to write")
    ap.add_argument("--title", default="", help="what the runs are, appended to the section heading")


def heading(text: str, title: str = "") -> str:
    """A section's markdown heading, with ``title`` in parentheses when given."""
    return f"## {text}" + (f" ({title})" if title else "")


def write_section(name: str, markdown: str, results: dict, docs: Path = ROOT / "docs" / "benchmarks.md") -> None:
    atomic_write_json(results_path(name), results)
    text = docs.read_text() if docs.exists() else "# Benchmarks\n"
    start, end = f"<!-- section:{name} -->", f"<!-- /section:{name} -->"
    block = f"{start}\n{markdown.strip()}\n{end}"
    if start in text:
        text = re.sub(re.escape(start) + r".*?" + re.escape(end), lambda _: block, text, flags=re.S)
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    atomic_write_text(docs, text)


def dump(obj) -> str:
    return json.dumps(obj, indent=2)

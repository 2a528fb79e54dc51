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
    ap.add_argument(
        "--overwrite", action="store_true", help="replace a section whose results came from another --work folder"
    )


def heading(text: str, title: str = "") -> str:
    """A section's markdown heading, with ``title`` in parentheses when given."""
    return f"## {text}" + (f" ({title})" if title else "")


BENCHMARKS = ROOT / "docs" / "benchmarks.md"
HAND_WRITTEN_TAIL = "## Measurements behind the defaults"
"""The heading of docs/benchmarks.md's closing hand-written notes; a new section is put above it."""


def save_results(name: str, results: dict) -> None:
    """Write docs/bench-NAME.json (the results behind section NAME, or behind one column of a combined one)."""
    atomic_write_json(results_path(name), results)


def load_results(names: list[str], has: tuple[str, ...] = ()) -> dict[str, dict]:
    """The saved results of each section in ``names`` that has a JSON file holding every key in ``has``."""
    found = {}
    for name in names:
        path = results_path(name)
        if path.exists():
            res = json.loads(path.read_text())
            if all(k in res for k in has):
                found[name] = res
    return found


def write_markdown(name: str, markdown: str, docs: Path = BENCHMARKS, drop: tuple[str, ...] = ()) -> None:
    """Put ``markdown`` between section NAME's markers (appended when new) and delete the sections in ``drop``
    (variants that a combined section now shows as columns)."""
    text = docs.read_text() if docs.exists() else "# Benchmarks\n"
    start, end = f"<!-- section:{name} -->", f"<!-- /section:{name} -->"
    block = f"{start}\n{markdown.strip()}\n{end}"
    if start in text:
        text = re.sub(re.escape(start) + r".*?" + re.escape(end), lambda _: block, text, flags=re.S)
    elif HAND_WRITTEN_TAIL in text:  # new sections go above the hand-written notes that end the file
        head, tail = text.split(HAND_WRITTEN_TAIL, 1)
        text = head.rstrip() + "\n\n" + block + "\n\n" + HAND_WRITTEN_TAIL + tail
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    for other in drop:
        if other != name:
            text = re.sub(
                r"\n*" + re.escape(f"<!-- section:{other} -->") + r".*?" + re.escape(f"<!-- /section:{other} -->"),
                "",
                text,
                flags=re.S,
            )
    atomic_write_text(docs, text)


def write_section(
    name: str, markdown: str, results: dict, docs: Path = BENCHMARKS, work: Path | None = None, overwrite: bool = False
) -> None:
    """docs/bench-NAME.json and section NAME of docs/benchmarks.md. With ``work`` (the folder the runs are in),
    the results record it, and a section whose results came from another folder is replaced only with
    ``overwrite``: a run of a few stages in a new folder does not silently take the place of a finished one."""
    if work is not None:
        path = results_path(name)
        earlier = json.loads(path.read_text()).get("work") if path.exists() else str(work)
        if earlier != str(work) and not overwrite:
            raise SystemExit(
                f"{path} holds results from {earlier or 'a work folder it does not record'}, not {work}: "
                "write another section (--section NAME) or pass --overwrite to replace it"
            )
        results = {**results, "work": str(work)}
    save_results(name, results)
    write_markdown(name, markdown, docs)


def table(header: list[str], rows: list[list[str]], blank: str = "-") -> list[str]:
    """A markdown table; value columns (after the first) that hold only ``blank`` are left out."""
    keep = [0] + [j for j in range(1, len(header)) if any(r[j] != blank for r in rows)]
    lines = ["| " + " | ".join(header[j] for j in keep) + " |", "|" + "---|" * len(keep)]
    return lines + ["| " + " | ".join(r[j] for j in keep) + " |" for r in rows]


def dump(obj) -> str:
    return json.dumps(obj, indent=2)

"""MkDocs hooks.

* A command page's ``<!-- rled-options: NAME -->`` marker becomes the table of that subcommand's
  options, read from the ``rled`` argument parser itself (so the pages cannot drift from the
  command line).
* The API pages name the packages as ``rled.robot_models``, ``rled.controllers``, ``rled.codegen``
  and ``rled.studies``; while the tree still installs them as top-level packages (no ``rled``
  package yet), ``::: rled.X`` is read as ``::: X``. Drop :func:`_package_names` once ``rled`` exists.
"""

from __future__ import annotations

import argparse
import re

_MARKER = re.compile(r"<!--\s*rled-options:\s*([a-z]+)\s*-->")
_API = re.compile(r"^(:::\s+)rled\.", re.MULTILINE)


def _package_names(markdown: str) -> str:
    """``::: rled.X`` as ``::: X`` while no ``rled`` package is importable (the pre-merge layout)."""
    import importlib.util

    if importlib.util.find_spec("rled") is not None or not _API.search(markdown):
        return markdown
    return _API.sub(r"\1", markdown)


def _parser_commands() -> dict[str, argparse.ArgumentParser]:
    try:
        from rled.studies import cli  # the package layout after the merge
    except ImportError:
        from studies import cli  # type: ignore[no-redef]
    cli._load_extra_commands()
    parser, _ = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _table(parser: argparse.ArgumentParser) -> str:
    rows = ["| option | default | what it does |", "|---|---|---|"]
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction) or action.help == argparse.SUPPRESS:
            continue
        if action.option_strings:
            flags = ", ".join(f"`{s}`" for s in action.option_strings)
            if action.nargs != 0:
                metavar = action.metavar or (action.dest.upper() if not action.choices else
                                             "{" + ",".join(map(str, action.choices)) + "}")
                flags += f" `{metavar}`"
        else:
            flags = f"`{action.metavar or action.dest}`"
        default = "" if action.default in (None, False, argparse.SUPPRESS, []) else f"`{action.default}`"
        text = (action.help or "").replace("|", "\\|").replace("\n", " ")
        flags = flags.replace("|", "/")  # a pipe would split the table cell
        rows.append(f"| {flags} | {default} | {text} |")
    return "\n".join(rows)


def on_page_markdown(markdown: str, page, config, files) -> str:  # noqa: ARG001 - the hook's signature
    markdown = _package_names(markdown)
    if not _MARKER.search(markdown):
        return markdown
    commands = _parser_commands()

    def table(m: re.Match[str]) -> str:
        name = m.group(1)
        if name not in commands:
            raise KeyError(f"{page.file.src_path}: rled has no subcommand {name!r}")
        return _table(commands[name])

    return _MARKER.sub(table, markdown)

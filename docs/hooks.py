"""MkDocs hooks.

* The API reference reads the package as it installs: ``rled`` with the folders pyproject.toml maps
  under it (``package-dir``), laid out as symbolic links in ``.cache/package-view`` (mkdocs.yml's
  mkdocstrings ``paths``) when MkDocs loads this hook.

* A command page's ``<!-- rled-options: NAME -->`` marker becomes the table of that subcommand's
  options, read from the ``rled`` argument parser itself (so the pages cannot drift from the
  command line).
"""

from __future__ import annotations

import argparse
import re
import shutil
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VIEW = ROOT / ".cache" / "package-view"

_MARKER = re.compile(r"<!--\s*rled-options:\s*([a-z]+)\s*-->")


def _parser_commands() -> dict[str, argparse.ArgumentParser]:
    from rled.studies import cli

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
                metavar = action.metavar or (
                    action.dest.upper() if not action.choices else "{" + ",".join(map(str, action.choices)) + "}"
                )
                flags += f" `{metavar}`"
        else:
            flags = f"`{action.metavar or action.dest}`"
        default = "" if action.default in (None, False, argparse.SUPPRESS, []) else f"`{action.default}`"
        text = (action.help or "").replace("|", "\\|").replace("\n", " ")
        flags = flags.replace("|", "/")  # a pipe would split the table cell
        rows.append(f"| {flags} | {default} | {text} |")
    return "\n".join(rows)


def on_page_markdown(markdown: str, page, config, files) -> str:
    if not _MARKER.search(markdown):
        return markdown
    commands = _parser_commands()

    def table(m: re.Match[str]) -> str:
        name = m.group(1)
        if name not in commands:
            raise KeyError(f"{page.file.src_path}: rled has no subcommand {name!r}")
        return _table(commands[name])

    return _MARKER.sub(table, markdown)


def lay_out_package() -> None:
    """Lay out ``rled`` as it installs under ``VIEW``: its own files and a link per mapped folder."""
    mapping = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    package = VIEW / "rled"
    if VIEW.exists():
        shutil.rmtree(VIEW)
    package.mkdir(parents=True)
    for source in (ROOT / "rled").glob("*.py"):
        shutil.copy2(source, package / source.name)  # a copy: a link would resolve back to the checkout
    for name, folder in mapping.items():
        (package / name.removeprefix("rled.")).symlink_to(ROOT / folder)


# When MkDocs loads this hook, which it does while reading mkdocs.yml: before any plugin's on_config,
# so the view exists when mkdocstrings resolves its paths (on a clean checkout too).
lay_out_package()

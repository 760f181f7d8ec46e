"""Build hooks of the documentation site (``mkdocs.yml`` → ``hooks``).

What the site shows about the code is generated from the code when the site is built,
never copied by hand:

* ``reference/cli-generated.md``: every ``fluxprobe`` command and option, walked from the
  argparse parser (``fluxprobe.cli.main.build_parser``);
* ``reference/http-generated.md`` and ``reference/openapi.json``: every route of the
  daemon, from the OpenAPI document of its app (``fluxprobe.server.app.build_app``);
* ``reference/store-format.md`` and ``reference/galvo-protocol.md``: the specifications
  that ship in the package (``storage/FORMAT.md``, ``drivers/GALVO_PROTOCOL.md``);
* ``gen/figures/*``: the figures, made from the simulated lab by
  ``scripts/docs_figures.py`` when one is missing (``FLUXPROBE_DOCS_FIGURES=force`` remakes
  them all);
* the equations: ``$…$`` and ``$$…$$`` on pages whose front matter says ``math: true`` are
  converted to MathML (latex2mathml) at build time, so they render offline with no script.

The generated pages are included where a hand-written page says
``{{ include "reference/cli-generated.md" }}`` — see :func:`on_page_markdown`.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from mkdocs.structure.files import File

REPO = Path(__file__).resolve().parents[1]
_GENERATED: dict[str, str] = {}


# ---------------------------------------------------------------------------- the CLI
def _md_cell(text: str) -> str:
    """One table cell: one line, pipes and brackets escaped (no accidental links)."""
    out = " ".join(str(text).split()).replace("|", "\\|")
    return out.replace("[", "\\[").replace("]", "\\]")


def _action_names(a: argparse.Action) -> str:
    if a.option_strings:
        names = ", ".join(f"`{s}`" for s in a.option_strings)
        if a.nargs != 0:
            mv = a.metavar or a.dest.upper()
            names += f" `{' '.join(mv) if isinstance(mv, tuple) else mv}`"
        return names
    mv = a.metavar or a.dest
    return f"`{' '.join(mv) if isinstance(mv, tuple) else mv}`"


def _command_md(parser: argparse.ArgumentParser, path: list[str], level: int) -> list[str]:
    fmt = parser._get_formatter()
    out = [f"{'#' * level} `{' '.join(path)}`", ""]
    if parser.description:
        out += [parser.description.strip(), ""]
    usage = parser.format_usage().strip()
    out += ["```text", usage.removeprefix("usage: "), "```", ""]
    rows, subs = [], None
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            subs = a
            continue
        if isinstance(a, argparse._HelpAction) or a.help == argparse.SUPPRESS:
            continue
        text = fmt._expand_help(a) if a.help else ""
        if a.choices and not isinstance(a.choices, dict):
            text += f" (one of {', '.join(f'`{c}`' for c in a.choices)})"
        rows.append(f"| {_action_names(a)} | {_md_cell(text)} |")
    if rows:
        out += ["| argument | meaning |", "|---|---|", *rows, ""]
    if subs is not None:
        helps = {c.dest: c.help for c in subs._choices_actions}
        for name, sub in subs.choices.items():
            if sub.description is None and helps.get(name):
                sub.description = helps[name]
            out += _command_md(sub, [*path, name], min(level + 1, 4))
    return out


def cli_markdown() -> str:
    os.environ["COLUMNS"] = "96"  # argparse wraps the usage lines at the terminal width
    from fluxprobe.cli.main import build_parser

    parser = build_parser()
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {c.dest: c.help for c in subs._choices_actions}
    fmt = parser._get_formatter()
    lines = ["```text", parser.format_usage().strip().removeprefix("usage: "), "```", ""]
    lines += ["| option | meaning |", "|---|---|"]
    lines += [
        f"| {_action_names(a)} | {_md_cell(fmt._expand_help(a))} |"
        for a in parser._actions
        if a.option_strings and not isinstance(a, argparse._HelpAction)
    ]
    lines += ["", "| command | what it does |", "|---|---|"]
    for name in subs.choices:
        lines.append(f"| [`{name}`](#fluxprobe-{name}) | {_md_cell(helps.get(name) or '')} |")
    lines.append("")
    for name, sub in subs.choices.items():
        if sub.description is None and helps.get(name):
            sub.description = helps[name]
        lines += _command_md(sub, ["fluxprobe", name], 2)
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- the HTTP API
def openapi_document() -> dict:
    from fluxprobe.server.app import build_app
    from fluxprobe.server.settings import Settings

    with tempfile.TemporaryDirectory(prefix="fluxprobe-docs-") as tmp:
        return build_app(Settings(data_dir=Path(tmp))).openapi()


def _schema_name(schema: dict | None) -> str:
    if not schema:
        return ""
    if "$ref" in schema:
        name = schema["$ref"].rsplit("/", 1)[-1]
        return f"[`{name}`](#schema-{name.lower()})"
    if schema.get("type") == "array":
        return f"list of {_schema_name(schema.get('items'))}"
    for key in ("anyOf", "oneOf"):
        if key in schema:
            return " or ".join(_schema_name(s) for s in schema[key])
    return f"`{schema.get('type', 'object')}`"


def http_markdown(doc: dict) -> str:
    out: list[str] = []
    by_tag: dict[str, list[tuple[str, str, dict]]] = {}
    for path, item in doc["paths"].items():
        for method, op in item.items():
            if method not in ("get", "post", "put", "patch", "delete"):
                continue
            tag = (op.get("tags") or ["other"])[0]
            by_tag.setdefault(tag, []).append((method.upper(), path, op))
    n_ops = sum(len(v) for v in by_tag.values())
    version = doc["info"]["version"]
    out += [f"{n_ops} operations, read from the daemon's app (version {version}).", ""]
    head = ["| operation | what it does | body | answers |", "|---|---|---|---|"]
    for tag in sorted(by_tag):
        out += [f"### {tag}", "", *head]
        for method, path, op in by_tag[tag]:
            body = ""
            rb = op.get("requestBody", {}).get("content", {})
            for ctype, media in rb.items():
                body = _schema_name(media.get("schema")) or f"`{ctype}`"
                if ctype != "application/json":
                    body += f" ({ctype})"
                break
            params = [p["name"] for p in op.get("parameters", []) if p.get("in") == "query"]
            what = _md_cell(op.get("summary") or op.get("operationId", ""))
            if params:
                what += " — query: " + ", ".join(f"`{p}`" for p in params)
            codes = ", ".join(sorted(op.get("responses", {})))
            out.append(f"| `{method} {path}` | {what} | {body} | {codes} |")
        out.append("")
    out += ["## Schemas", ""]
    for name, schema in sorted(doc.get("components", {}).get("schemas", {}).items()):
        out += [f"### `{name}` {{#schema-{name.lower()}}}", ""]
        if schema.get("description"):
            out += [_md_cell(schema["description"]), ""]
        props = schema.get("properties") or {}
        if props:
            req = set(schema.get("required", []))
            out += ["| field | type | meaning |", "|---|---|---|"]
            for pname, p in props.items():
                typ = (
                    _schema_name(p)
                    if ("$ref" in p or "anyOf" in p or "items" in p)
                    else (f"`{p.get('type', 'any')}`")
                )
                star = " (required)" if pname in req else ""
                out.append(f"| `{pname}`{star} | {typ} | {_md_cell(p.get('description', ''))} |")
            out.append("")
        elif "enum" in schema:
            out += ["one of " + ", ".join(f"`{v}`" for v in schema["enum"]), ""]
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------------------ math
_FENCE = re.compile(r"^(```|~~~).*?^\1[^\n]*$", re.M | re.S)
_CODE = re.compile(r"`[^`\n]+`")
_BLOCK = re.compile(r"\$\$(.+?)\$\$", re.S)
_INLINE = re.compile(r"(?<![\\$])\$(?!\s)([^$\n]+?)(?<!\s)\$(?!\$)")


def _mathml(tex: str, display: str) -> str:
    from latex2mathml.converter import convert

    return convert(tex.strip(), display=display).replace("\n", "")


def math_to_mathml(markdown: str) -> str:
    """``$$…$$`` (a block) and ``$…$`` (inline) to MathML, leaving code alone."""
    keep: list[str] = []

    def hold(m: re.Match) -> str:
        keep.append(m.group(0))
        return f"\x00{len(keep) - 1}\x00"

    text = _FENCE.sub(hold, markdown)
    text = _CODE.sub(hold, text)
    text = _BLOCK.sub(lambda m: "\n\n" + _mathml(m.group(1), "block") + "\n\n", text)
    # inline: inside a span, since Python-Markdown takes a line that starts with <math> for
    # a block of raw HTML
    text = _INLINE.sub(lambda m: f'<span class="math">{_mathml(m.group(1), "inline")}</span>', text)
    return re.sub("\x00(\\d+)\x00", lambda m: keep[int(m.group(1))], text)


# ----------------------------------------------------------------------------- hooks
def on_pre_build(config) -> None:
    """Make the figures if any is missing; generate the reference pages' content."""
    force = os.environ.get("FLUXPROBE_DOCS_FIGURES") == "force"
    cmd = [sys.executable, str(REPO / "scripts" / "docs_figures.py")]
    cmd += ["--force"] if force else []
    subprocess.run(cmd, check=True, cwd=REPO)
    _GENERATED.clear()
    _GENERATED["reference/cli-generated.md"] = cli_markdown()
    doc = openapi_document()
    _GENERATED["reference/openapi.json"] = json.dumps(doc, indent=1)
    _GENERATED["reference/http-generated.md"] = http_markdown(doc)
    for src, dest in (
        ("storage/FORMAT.md", "reference/store-format.md"),
        ("drivers/GALVO_PROTOCOL.md", "reference/galvo-protocol.md"),
    ):
        body = (REPO / src).read_text(encoding="utf-8")
        note = (
            f'\n\n!!! note "Source"\n    This page is `{src}`, which ships in the package; '
            "it is copied here when the site is built.\n"
        )
        first, _, rest = body.partition("\n")
        _GENERATED[dest] = first + note + rest


def on_files(files, config):
    for uri, content in _GENERATED.items():
        if uri.endswith("-generated.md"):
            continue  # included into their pages, not pages themselves
        files.append(File.generated(config, uri, content=content))
    return files


_INCLUDE = re.compile(r'\{\{ include "([^"]+)" \}\}')


def on_page_markdown(markdown, page, config, files):
    def include(m: re.Match) -> str:
        uri = m.group(1)
        if uri in _GENERATED:
            return _GENERATED[uri]
        return (Path(config["docs_dir"]) / uri).read_text(encoding="utf-8")

    markdown = _INCLUDE.sub(include, markdown)
    if page.meta.get("math"):
        markdown = math_to_mathml(markdown)
    return markdown

"""A tiny report document model rendered to Markdown and to self-contained HTML.

A report is a list of blocks (:class:`Heading`, :class:`Para`, :class:`Code`,
:class:`TableBlock`, :class:`FigureBlock`). :func:`render_markdown` refers to figures
as files next to ``report.md``; :func:`render_html` embeds them as base64 ``data:``
URIs so the one file opens anywhere (no network, no sibling files needed);
:class:`LinksBlock` rows link, relative to the report's folder, to the run files beside it
(each arm's ``result.json`` and ``replay.rrd``).
"""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass

from dodgelab.report.tables import Table


@dataclass
class Heading:
    text: str
    level: int = 2


@dataclass
class Para:
    text: str


@dataclass
class Code:
    text: str


@dataclass
class TableBlock:
    table: Table


@dataclass
class FigureBlock:
    name: str  # file name under figures/, e.g. "success_rate.png"
    caption: str
    png: bytes


@dataclass
class LinkRow:
    """One trial's links: ``links`` are (text, href) pairs, hrefs relative to the report's
    folder (``runs/uad/T/result.json``); ``command`` a shell command shown beside them."""

    label: str
    links: list[tuple[str, str]]
    command: str | None = None


@dataclass
class LinksBlock:
    """Per-trial links to each arm's files and the command opening the arms side by side."""

    rows: list[LinkRow]
    title: str = ""


Block = Heading | Para | Code | TableBlock | FigureBlock | LinksBlock


def _md_cell(s: str) -> str:
    return s.replace("|", "\\|").replace("\n", " ")


def md_table(t: Table) -> str:
    """A GitHub-flavoured Markdown table (title in bold above, notes in italics below)."""
    align = t.align or (["l"] + ["r"] * (len(t.headers) - 1))
    sep = [":---" if a == "l" else "---:" for a in align]
    lines = [f"**{t.title}**", ""] if t.title else []
    lines.append("| " + " | ".join(_md_cell(h) for h in t.headers) + " |")
    lines.append("| " + " | ".join(sep) + " |")
    for r in t.rows:
        lines.append("| " + " | ".join(_md_cell(c) for c in r) + " |")
    for n in t.notes:
        lines += ["", f"*{n}*"]
    return "\n".join(lines)


def render_markdown(blocks: list[Block], fig_dir: str = "figures") -> str:
    """Markdown text; figures as ``![caption](figures/NAME)``."""
    out: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            out.append("#" * b.level + " " + b.text)
        elif isinstance(b, Para):
            out.append(b.text)
        elif isinstance(b, Code):
            out.append("```\n" + b.text + "\n```")
        elif isinstance(b, TableBlock):
            out.append(md_table(b.table))
        elif isinstance(b, FigureBlock):
            out.append(f"![{b.caption}]({fig_dir}/{b.name})\n\n*{b.caption}*")
        elif isinstance(b, LinksBlock):
            out.append(md_links(b))
    return "\n\n".join(out) + "\n"


def _md_href(href: str) -> str:
    return href.replace(" ", "%20").replace("(", "%28").replace(")", "%29")


def md_links(b: LinksBlock) -> str:
    """A Markdown list: one line per trial, its links then its command."""
    lines = [f"**{b.title}**", ""] if b.title else []
    for r in b.rows:
        links = " · ".join(f"[{_md_cell(t)}]({_md_href(h)})" for t, h in r.links)
        cmd = f" — `{r.command}`" if r.command else ""
        lines.append(f"- **{_md_cell(r.label)}**: {links}{cmd}")
    return "\n".join(lines)


CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 2em auto;
       max-width: 1150px; color: #222; line-height: 1.45; padding: 0 1em;
       background: #f7f7f5; }
h1 { border-bottom: 2px solid #444; padding-bottom: .2em; }
h2 { border-bottom: 1px solid #bbb; padding-bottom: .15em; margin-top: 1.6em; }
table { border-collapse: collapse; margin: .6em 0; font-size: 13px; }
th, td { border: 1px solid #ccc; padding: 3px 8px; }
th { background: #e8e8e4; } td { background: #fcfcfa; }
td.r, th.r { text-align: right; } td.l, th.l { text-align: left; }
p.ttitle { font-weight: bold; margin: 1em 0 .2em 0; }
p.note { font-size: 12px; color: #555; font-style: italic; margin: .2em 0; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 13px; color: #444; }
pre { background: #f6f6f6; padding: .6em; overflow-x: auto; font-size: 12px; }
table.links { table-layout: fixed; width: 100%; }
table.links td { vertical-align: top; overflow-wrap: anywhere; }
table.links code { font-size: 11px; overflow-wrap: anywhere; }
"""


def html_links(b: LinksBlock) -> str:
    """The links as a fixed-width table (long paths and commands wrap, never overflow)."""
    esc = html.escape
    parts = [f'<p class="ttitle">{esc(b.title)}</p>'] if b.title else []
    cmd = any(r.command for r in b.rows)
    parts.append('<table class="links"><colgroup><col style="width:14%">'
                 + ('<col style="width:40%"><col style="width:46%">' if cmd else "<col>")
                 + "</colgroup>")
    parts.append("<tr><th class=\"l\">trial</th><th class=\"l\">files</th>"
                 + ("<th class=\"l\">side by side</th>" if cmd else "") + "</tr>")
    for r in b.rows:
        links = " · ".join(f'<a href="{esc(h, quote=True)}">{esc(t)}</a>' for t, h in r.links)
        parts.append(f'<tr><td class="l">{esc(r.label)}</td><td class="l">{links}</td>'
                     + (f'<td class="l"><code>{esc(r.command or "")}</code></td>' if cmd
                        else "") + "</tr>")
    parts.append("</table>")
    return "\n".join(parts)


def html_table(t: Table) -> str:
    """An HTML ``<table>`` with a caption and the notes below it."""
    esc = html.escape
    align = t.align or (["l"] + ["r"] * (len(t.headers) - 1))
    parts = [f'<p class="ttitle">{esc(t.title)}</p>'] if t.title else []
    parts.append("<table>")
    parts.append("<tr>" + "".join(f'<th class="{a}">{esc(h)}</th>'
                                  for h, a in zip(t.headers, align, strict=False)) + "</tr>")
    for r in t.rows:
        parts.append("<tr>" + "".join(f'<td class="{a}">{esc(c)}</td>'
                                      for c, a in zip(r, align, strict=False)) + "</tr>")
    parts.append("</table>")
    parts += [f'<p class="note">{esc(n)}</p>' for n in t.notes]
    return "\n".join(parts)


def render_html(blocks: list[Block], title: str) -> str:
    """One self-contained HTML page: inline CSS, figures as base64 PNG data URIs."""
    esc = html.escape
    body: list[str] = []
    for b in blocks:
        if isinstance(b, Heading):
            body.append(f"<h{b.level}>{esc(b.text)}</h{b.level}>")
        elif isinstance(b, Para):
            body.append(f"<p>{_inline(b.text)}</p>")
        elif isinstance(b, Code):
            body.append(f"<pre>{esc(b.text)}</pre>")
        elif isinstance(b, TableBlock):
            body.append(html_table(b.table))
        elif isinstance(b, FigureBlock):
            data = base64.b64encode(b.png).decode("ascii")
            body.append(f'<figure id="fig-{esc(b.name.removesuffix(".png"))}">'
                        f'<img alt="{esc(b.caption)}" src="data:image/png;base64,{data}">'
                        f"<figcaption>{esc(b.caption)}</figcaption></figure>")
        elif isinstance(b, LinksBlock):
            body.append(html_links(b))
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{esc(title)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n"
            + "\n".join(body) + "\n</body>\n</html>\n")


def _inline(text: str) -> str:
    """Escape, then render Markdown ``code`` spans (the only inline markup the report uses)."""
    parts = html.escape(text).split("`")
    return "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))

"""A report as a small tree of blocks, rendered with one shape to self-contained HTML (figures
embedded) and to Markdown (figures linked as the files beside it).

Blocks: :class:`Para` (a sentence or two; ``**bold**`` allowed), :class:`Bullets`, :class:`Table`,
:class:`Figure`, :class:`Side` (a figure beside its numbers), :class:`Fold` (folded away, ``<details>``)
and :class:`Section` (a titled, anchored part; level 2 and 3 sections make the table of contents).
A section with ``role="provenance"`` is wrapped in :data:`PROVENANCE_BEGIN` / :data:`PROVENANCE_END`
comments: everything run-specific (dates, wall times, machine) sits between them, so
:func:`strip_provenance` leaves the part of a report that depends on the results only.
"""

from __future__ import annotations

import base64
import html
import re
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Para", "Bullets", "Table", "Figure", "Side", "Fold", "Section", "Document", "to_html", "to_markdown",
           "strip_provenance", "PROVENANCE_BEGIN", "PROVENANCE_END"]

PROVENANCE_BEGIN = "<!-- provenance: run-specific (dates, wall times, machine), not part of the results -->"
PROVENANCE_END = "<!-- /provenance -->"


@dataclass(frozen=True)
class Para:
    text: str
    role: str = ""
    """CSS class: 'reading' (the one-line reading of a section), 'note', ''"""


@dataclass(frozen=True)
class Bullets:
    items: tuple
    role: str = ""


@dataclass(frozen=True)
class Table:
    header: tuple
    rows: tuple
    caption: str = ""
    bold: frozenset = frozenset()
    """(row, column) cells set in bold (the best value of a row)"""
    left: int = 1
    """leading columns aligned left (labels); the others right (numbers)"""
    id: str = ""


@dataclass(frozen=True)
class Figure:
    file: str
    """file name in the report's folder"""
    alt: str
    """what the image shows, for a reader who cannot see it"""
    caption: str
    """what to look at"""


@dataclass(frozen=True)
class Side:
    """``main`` (a figure) beside ``side`` (its numbers and reading); stacked on narrow screens"""

    main: tuple
    side: tuple
    role: str = ""


@dataclass(frozen=True)
class Fold:
    summary: str
    blocks: tuple


@dataclass(frozen=True)
class Section:
    id: str
    title: str
    blocks: tuple
    level: int = 2
    role: str = ""
    toc: bool = True


@dataclass(frozen=True)
class Document:
    title: str
    subtitle: str
    lead: tuple
    """blocks of the first screen, above the table of contents"""
    sections: tuple
    css: str = ""
    meta: dict = field(default_factory=dict)


# ------------------------------------------------------------------------------------------------
# HTML
# ------------------------------------------------------------------------------------------------
_MIME = {".svg": "image/svg+xml", ".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg"}


def _inline(text: str) -> str:
    """escape, then ``**bold**`` -> <strong>"""
    return re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", html.escape(str(text), quote=False))


def _attr(text: str) -> str:
    return html.escape(str(text), quote=True)


def _html_block(b, folder: Path, out: list) -> None:
    if isinstance(b, Para):
        out.append(f"<p class='{b.role}'>{_inline(b.text)}</p>" if b.role else f"<p>{_inline(b.text)}</p>")
    elif isinstance(b, Bullets):
        out.append(f"<ul class='{b.role}'>" + "".join(f"<li>{_inline(i)}</li>" for i in b.items) + "</ul>")
    elif isinstance(b, Table):
        out.append(f"<div class='table-wrap'><table{f' id={_attr(b.id)!r}' if b.id else ''}>")
        if b.caption:
            out.append(f"<caption>{_inline(b.caption)}</caption>")
        if b.header:
            out.append("<thead><tr>" + "".join(f"<th class='{'l' if j < b.left else 'r'}'>{_inline(h)}</th>"
                                               for j, h in enumerate(b.header)) + "</tr></thead>")
        out.append("<tbody>")
        for i, row in enumerate(b.rows):
            cells = []
            for j, c in enumerate(row):
                txt = _inline(c)
                if (i, j) in b.bold:
                    txt = f"<strong>{txt}</strong>"
                cells.append(f"<td class='{'l' if j < b.left else 'r'}'>{txt}</td>")
            out.append("<tr>" + "".join(cells) + "</tr>")
        out.append("</tbody></table></div>")
    elif isinstance(b, Figure):
        p = folder / b.file
        mime = _MIME.get(p.suffix.lower(), "application/octet-stream")
        data = base64.b64encode(p.read_bytes()).decode("ascii")
        out.append(f"<figure id={_attr('fig-' + p.stem)!r}><img src='data:{mime};base64,{data}' alt={_attr(b.alt)!r}>"
                   f"<figcaption>{_inline(b.caption)}</figcaption></figure>")
    elif isinstance(b, Side):
        out.append(f"<div class='side {b.role}'><div class='main'>")
        for x in b.main:
            _html_block(x, folder, out)
        out.append("</div><div class='aside'>")
        for x in b.side:
            _html_block(x, folder, out)
        out.append("</div></div>")
    elif isinstance(b, Fold):
        out.append(f"<details><summary>{_inline(b.summary)}</summary>")
        for x in b.blocks:
            _html_block(x, folder, out)
        out.append("</details>")
    elif isinstance(b, Section):
        if b.role == "provenance":
            out.append(PROVENANCE_BEGIN)
        out.append(f"<section id={_attr(b.id)!r}{f' class={_attr(b.role)!r}' if b.role else ''}>"
                   f"<h{b.level}>{_inline(b.title)}</h{b.level}>")
        for x in b.blocks:
            _html_block(x, folder, out)
        out.append("</section>")
        if b.role == "provenance":
            out.append(PROVENANCE_END)
    else:  # pragma: no cover - a programming error
        raise TypeError(f"unknown report block {type(b).__name__}")


def _toc(sections) -> list:
    """[(id, title, [(id, title) of its subsections])] of the sections in the table of contents"""
    return [(s.id, s.title, [(x.id, x.title) for x in s.blocks if isinstance(x, Section) and x.toc])
            for s in sections if isinstance(s, Section) and s.toc]


def to_html(doc: Document, folder) -> str:
    """the document as one self-contained HTML page (figures of ``folder`` embedded as data URIs)"""
    folder = Path(folder)
    out = ["<!DOCTYPE html>", "<html lang='en'><head><meta charset='utf-8'>",
           "<meta name='viewport' content='width=device-width, initial-scale=1'>",
           f"<title>{html.escape(doc.title)}</title><style>{doc.css}</style></head><body>",
           f"<header><h1>{_inline(doc.title)}</h1><p class='subtitle'>{_inline(doc.subtitle)}</p></header>"]
    for b in doc.lead:
        _html_block(b, folder, out)
    toc = _toc(doc.sections)
    if toc:
        out.append("<nav id='contents' class='toc'><h2>Contents</h2><ul>")
        for sid, title, subs in toc:
            inner = " · ".join(f"<a href='#{_attr(i)}'>{_inline(t)}</a>" for i, t in subs)
            out.append(f"<li><a href='#{_attr(sid)}'>{_inline(title)}</a>"
                       + (f"<span class='sub'>: {inner}</span>" if inner else "") + "</li>")
        out.append("</ul></nav>")
    for s in doc.sections:
        _html_block(s, folder, out)
    out.append("</body></html>")
    return "\n".join(out) + "\n"


# ------------------------------------------------------------------------------------------------
# Markdown
# ------------------------------------------------------------------------------------------------
def _cell(c) -> str:
    return str(c).replace("|", "\\|").replace("\n", " ")


def _md_block(b, out: list) -> None:
    if isinstance(b, Para):
        out += [f"*{b.text}*" if b.role == "reading" else b.text, ""]
    elif isinstance(b, Bullets):
        out += [f"- {i}" for i in b.items] + [""]
    elif isinstance(b, Table):
        if b.caption:
            out += [f"*{b.caption}*", ""]
        out.append("| " + " | ".join(_cell(h) for h in (b.header or [""] * len(b.rows[0] if b.rows else 1))) + " |")
        ncol = len(b.header) if b.header else (len(b.rows[0]) if b.rows else 1)
        out.append("|" + "|".join("---" if j < b.left else "---:" for j in range(ncol)) + "|")
        for i, row in enumerate(b.rows):
            out.append("| " + " | ".join(f"**{_cell(c)}**" if (i, j) in b.bold and str(c) else _cell(c)
                                         for j, c in enumerate(row)) + " |")
        out.append("")
    elif isinstance(b, Figure):
        out += [f"![{b.alt}]({b.file})", "", f"*{b.caption}*", ""]
    elif isinstance(b, Side):
        for x in b.main + b.side:
            _md_block(x, out)
    elif isinstance(b, Fold):
        out += ["<details>", f"<summary>{html.escape(b.summary)}</summary>", ""]
        for x in b.blocks:
            _md_block(x, out)
        out += ["</details>", ""]
    elif isinstance(b, Section):
        if b.role == "provenance":
            out += [PROVENANCE_BEGIN, ""]
        out += [f"<a id=\"{b.id}\"></a>", "", f"{'#' * b.level} {b.title}", ""]
        for x in b.blocks:
            _md_block(x, out)
        if b.role == "provenance":
            out += [PROVENANCE_END, ""]
    else:  # pragma: no cover
        raise TypeError(f"unknown report block {type(b).__name__}")


def to_markdown(doc: Document) -> str:
    """the document as Markdown with the same order of parts; figures are links to their files"""
    out = [f"# {doc.title}", "", doc.subtitle, ""]
    for b in doc.lead:
        _md_block(b, out)
    toc = _toc(doc.sections)
    if toc:
        out += ["## Contents", ""]
        for sid, title, subs in toc:
            out.append(f"- [{title}](#{sid})" + (": " + " · ".join(f"[{t}](#{i})" for i, t in subs) if subs else ""))
        out.append("")
    for s in doc.sections:
        _md_block(s, out)
    return "\n".join(out).rstrip("\n") + "\n"


def strip_provenance(text: str) -> str:
    """``text`` (a report) without its run-specific provenance part: what must be byte-identical
    between two runs of the same study"""
    return re.sub(re.escape(PROVENANCE_BEGIN) + r".*?" + re.escape(PROVENANCE_END), PROVENANCE_BEGIN + PROVENANCE_END,
                  text, flags=re.S)

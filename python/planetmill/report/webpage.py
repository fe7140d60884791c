"""report.html from report.md, rendered by markdown-it-py (CommonMark with tables)."""

from __future__ import annotations

import html

from markdown_it import MarkdownIt

#: The page's look: readable width, ruled tables, figures no wider than the page.
STYLE = (
    "body{font-family:sans-serif;max-width:60em;margin:2em auto;padding:0 1em;line-height:1.4}"
    "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #999;padding:2px 6px;text-align:right}"
    "img{max-width:100%}code{background:#eee}pre{background:#f4f4f4;padding:0.5em;overflow-x:auto}"
)


def _renderer() -> MarkdownIt:
    # Raw HTML in the markdown is shown as text, not passed through: the report writes none,
    # and a value that happens to contain '<' stays visible.
    return MarkdownIt("commonmark", {"html": False, "xhtmlOut": False}).enable("table")


def markdown_to_html(md: str, title: str = "planetmill report") -> str:
    """A standalone HTML page of the markdown ``md`` (CommonMark and pipe tables)."""
    body = _renderer().render(md)
    return (f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title>"
            f"<style>{STYLE}</style></head>\n<body>\n{body}</body></html>\n")

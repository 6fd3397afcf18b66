"""The HTML of the report: one self-contained file (inline CSS, no script, no external resource).

Everything the page shows is escaped here; plots come in as data URIs (:mod:`report.plots`).
"""

from __future__ import annotations

import html
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

__all__ = [
    "Raw",
    "Section",
    "badge",
    "esc",
    "figure",
    "fmt",
    "kv_table",
    "paragraph",
    "render_document",
    "table",
]


class Raw(str):
    """Text that is already HTML (not escaped again)."""


def esc(x: object) -> str:
    """Escape ``x`` for HTML unless it is :class:`Raw`."""
    return x if isinstance(x, Raw) else html.escape(str(x), quote=True)


def fmt(x: object, digits: int = 3) -> str:
    """A number for people: ``digits`` significant digits, '-' for None/NaN."""
    if x is None:
        return "\u2013"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return f"{x:d}"
    if isinstance(x, float):
        if not math.isfinite(x):
            return "\u2013"
        if abs(x) >= 10 ** digits:
            return f"{x:,.0f}"
        return f"{x:.{digits}g}"
    return str(x)


def badge(passed: bool | None, text: str | None = None) -> Raw:
    """A pass / fail / n/a pill."""
    cls, default = {True: ("pass", "pass"), False: ("fail", "fail"), None: ("na", "n/a")}[passed]
    return Raw(f'<span class="badge {cls}">{esc(text or default)}</span>')


def table(headers: Sequence[str], rows: Iterable[Sequence[object]], *, cls: str = "",
          numeric: Sequence[int] = ()) -> Raw:
    """An HTML table; cells are escaped unless :class:`Raw`; ``numeric`` columns align right."""
    num = set(numeric)
    head = "".join(f"<th>{esc(h)}</th>" for h in headers)
    body = []
    for r in rows:
        cells = "".join(
            f'<td class="num">{esc(c)}</td>' if j in num else f"<td>{esc(c)}</td>"
            for j, c in enumerate(r))
        body.append(f"<tr>{cells}</tr>")
    c = f' class="{esc(cls)}"' if cls else ""
    return Raw(f"<table{c}><thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>")


def kv_table(pairs: Iterable[tuple[str, object]]) -> Raw:
    """A two-column key/value table."""
    rows = "".join(f"<tr><th>{esc(k)}</th><td>{esc(v)}</td></tr>" for k, v in pairs)
    return Raw(f'<table class="kv"><tbody>{rows}</tbody></table>')


def figure(uri: str, caption: str, *, alt: str = "") -> Raw:
    """An embedded plot with its caption."""
    return Raw(f'<figure><img src="{esc(uri)}" alt="{esc(alt or caption)}">'
               f"<figcaption>{esc(caption)}</figcaption></figure>")


def paragraph(text: str, cls: str = "") -> Raw:
    c = f' class="{esc(cls)}"' if cls else ""
    return Raw(f"<p{c}>{esc(text)}</p>")


@dataclass
class Section:
    """One section of the report: an anchor id, a title, its HTML body and its state.

    ``status`` is ``"ok"``, ``"partial"`` (some parts missing) or ``"missing"`` (nothing to
    show); ``message`` says why, in one line.
    """

    id: str
    title: str
    body: list[str] = field(default_factory=list)
    status: str = "ok"
    message: str = ""

    def add(self, *parts: str) -> None:
        self.body.extend(parts)


_CSS = """
:root{--fg:#1d2430;--muted:#5b6676;--line:#d9dee6;--bg:#fff;--soft:#f5f7fa;--ok:#157347;
--bad:#b02a37;--na:#6c757d;--accent:#1f5fbf}
*{box-sizing:border-box}
body{margin:0;font:14px/1.5 system-ui,-apple-system,"Segoe UI",Roboto,"DejaVu Sans",sans-serif;
color:var(--fg);background:var(--bg)}
header{padding:18px 28px;border-bottom:1px solid var(--line);background:var(--soft)}
header h1{margin:0 0 4px;font-size:22px}
header .meta{color:var(--muted);font-size:13px}
.layout{display:flex;align-items:flex-start}
nav{position:sticky;top:0;min-width:210px;max-width:230px;padding:18px 14px;font-size:13px;
border-right:1px solid var(--line);height:100vh;overflow:auto}
nav a{display:block;color:var(--fg);text-decoration:none;padding:3px 6px;border-radius:4px}
nav a:hover{background:var(--soft)}
nav .st{float:right;font-size:11px;color:var(--muted)}
main{padding:8px 28px 40px;max-width:1080px;flex:1;min-width:0;overflow-x:auto}
section{border-bottom:1px solid var(--line);padding:10px 0 18px}
h2{font-size:18px;margin:14px 0 6px}
h3{font-size:15px;margin:14px 0 4px}
.msg{color:var(--muted);font-style:italic}
.banner{padding:.4em .6em;border:1px solid var(--muted);border-radius:4px}
.warn{color:#8a5300}
table{border-collapse:collapse;margin:6px 0 12px;font-size:13px}
th,td{border-bottom:1px solid var(--line);padding:4px 10px;text-align:left;vertical-align:top}
thead th{background:var(--soft);font-weight:600}
td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
table.kv th{font-weight:500;color:var(--muted)}
figure{margin:8px 0 14px}
figure img{max-width:100%;height:auto;border:1px solid var(--line);border-radius:4px}
figcaption{color:var(--muted);font-size:12px}
.badge{display:inline-block;padding:1px 8px;border-radius:10px;font-size:12px;color:#fff;
font-weight:600}
.badge.pass{background:var(--ok)}.badge.fail{background:var(--bad)}.badge.na{background:var(--na)}
.sev-error{color:var(--bad);font-weight:600}.sev-warning{color:#8a5300}.sev-info{color:var(--muted)}
.cards{display:flex;flex-wrap:wrap;gap:10px;margin:8px 0}
.card{border:1px solid var(--line);border-radius:6px;padding:8px 12px;min-width:150px}
.card .v{font-size:18px;font-weight:600}.card .k{color:var(--muted);font-size:12px}
footer{color:var(--muted);font-size:12px;padding:10px 28px}
@media print{nav{display:none}}
"""


def cards(items: Iterable[tuple[str, str]]) -> Raw:
    """Headline figures as small cards: (label, value)."""
    inner = "".join(f'<div class="card"><div class="v">{esc(v)}</div>'
                    f'<div class="k">{esc(k)}</div></div>' for k, v in items)
    return Raw(f'<div class="cards">{inner}</div>')


__all__.append("cards")


def render_document(title: str, meta: Sequence[str], sections: Sequence[Section],
                    footer: str = "") -> str:
    """The whole page: header, navigation, the sections, a footer."""
    nav = "".join(
        f'<a href="#{esc(s.id)}">{esc(s.title)}'
        f'{"" if s.status == "ok" else f"<span class=st>{esc(s.status)}</span>"}</a>'
        for s in sections)
    body = []
    for s in sections:
        msg = f'<p class="msg">{esc(s.message)}</p>' if s.message else ""
        body.append(f'<section id="{esc(s.id)}" data-status="{esc(s.status)}">'
                    f"<h2>{esc(s.title)}</h2>{msg}{''.join(s.body)}</section>")
    meta_html = " &middot; ".join(esc(m) for m in meta)
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
        f"<title>{esc(title)}</title><style>{_CSS}</style></head><body>"
        f"<header><h1>{esc(title)}</h1><div class=\"meta\">{meta_html}</div></header>"
        f"<div class=\"layout\"><nav>{nav}</nav><main>{''.join(body)}</main></div>"
        f"<footer>{esc(footer)}</footer></body></html>\n"
    )

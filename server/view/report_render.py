"""A run report (:class:`server.task.run_report.RunReport`) laid out for print: HTML with
print CSS, and PDF.

The PDF is laid out by matplotlib (already a dependency) as text pages: a
``matplotlib.figure.Figure`` per A4 page written by ``backend_pdf.PdfPages``, never pyplot's
global state, so it is safe on the server's worker threads. Printing the HTML with a
headless Chromium would give the same look, but it would put a browser (hundreds of MB, a
process per report) on the console's host, which needs none. The PDF's document info
(title, subject, keywords) names the run and its outcome, so a filed PDF is found by them.
"""

from __future__ import annotations

import html
import io
import time

from manway.server.task.run_report import RunReport

A4_IN = (8.27, 11.69)
LINES_PER_PAGE = 58
WRAP = 100  # characters per PDF line


def _t(ts: float | None) -> str:
    return "–" if ts is None else time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(ts)) + " UTC"


def _sections(r: RunReport) -> list[tuple[str, list[str], list[list[str]]]]:
    """(title, column heads, rows of text) for each section, shared by the HTML and the PDF."""
    out = [("Run", ["", ""], [
        ["run", str(r.run_id)], ["outcome", r.outcome + (f": {r.outcome_reason}" if r.outcome_reason else "")],
        ["started", _t(r.started)], ["ended", _t(r.ended)], ["duration", f"{r.duration_s:.1f} s"],
        ["started by", r.started_by or "–"], ["site", r.site or "–"], ["site file sha256", r.site_sha256 or "–"]])]
    out.append(("Phases", ["phase", "result", "wall time"], [
        [p.phase, "done" if p.ok else f"failed: {p.error}", "–" if p.wall_s is None else f"{p.wall_s:.1f} s"]
        for p in r.phases]))
    out.append(("Figures", ["phase", "figure", "value"], [
        [f.phase, f.label, f"{f.value:g} {f.unit}".strip()] for f in r.figures]))
    out.append(("Holds and decisions", ["held at", "hold", "decision", "reason", "by"], [
        [_t(h.ts), f"{h.point}: {h.summary}", h.decision or "none", h.reason or "–", h.by or "–"] for h in r.holds]))
    out.append(("Stops", ["time", "stop", "detail", "by"], [
        [_t(s.ts), s.kind, s.detail or "–", s.by or "–"] for s in r.stops]))
    out.append(("Recoveries", ["time", "recovery", "result", "by"], [
        [_t(x.ts), f"{x.action}: {x.detail}".rstrip(": "), "–" if x.ok is None else ("done" if x.ok else "failed"),
         x.by or "–"] for x in r.recoveries]))
    h = r.head
    out.append(("Run log verification", ["", ""], [
        ["chain check", "ok" if h.chain_ok else f"FAILED: {h.reason}"],
        ["this run's rows", f"{h.first_row}-{h.last_row}"],
        ["signed head: rows", str(h.rows)], ["head hash", h.head_hash], ["signed at", _t(h.time)],
        ["signature (HMAC-SHA256)", h.signature]]))
    return out


def title(r: RunReport) -> str:
    return f"Manway run {r.run_id} report: {r.outcome}"


CSS = """
body { font: 14px/1.45 system-ui, sans-serif; color: #111; background: #fff; margin: 2rem auto; max-width: 60rem; }
h1 { font-size: 1.5rem; } h2 { font-size: 1.1rem; margin-top: 1.4rem; border-bottom: 1px solid #888; }
table { border-collapse: collapse; width: 100%; } th, td { text-align: left; padding: .2rem .5rem; vertical-align: top;
  border-bottom: 1px solid #ccc; } th { background: #eee; } td.hash { font-family: monospace; word-break: break-all; }
.outcome { font-weight: 700; } .none { color: #444; font-style: italic; }
@media print { body { margin: 0; max-width: none; font-size: 10pt; } h2 { break-after: avoid; }
  tr { break-inside: avoid; } @page { size: A4; margin: 15mm; } }
"""


def report_html(r: RunReport) -> str:
    """A standalone HTML page (its own print CSS) of the report."""
    e = html.escape
    parts = [f"<!doctype html><html lang='en'><head><meta charset='utf-8'><title>{e(title(r))}</title>"
             f"<style>{CSS}</style></head><body><main>",
             f"<h1>{e(title(r))}</h1>"]
    for name, heads, rows in _sections(r):
        parts.append(f"<section><h2>{e(name)}</h2>")
        if not rows:
            parts.append("<p class='none'>none in this run</p></section>")
            continue
        parts.append("<table>")
        if any(heads):
            parts.append("<thead><tr>" + "".join(f"<th scope='col'>{e(x)}</th>" for x in heads) + "</tr></thead>")
        parts.append("<tbody>")
        for row in rows:
            cells = [f"<th scope='row'>{e(row[0])}</th>" if not any(heads) else f"<td>{e(row[0])}</td>"]
            cells += [f"<td class='hash'>{e(c)}</td>" if len(c) == 64 else f"<td>{e(c)}</td>" for c in row[1:]]
            parts.append("<tr>" + "".join(cells) + "</tr>")
        parts.append("</tbody></table></section>")
    parts.append(f"<p>Printed {e(_t(time.time()))} from the console's run log.</p></main></body></html>")
    return "".join(parts)


def _wrap(text: str, width: int = WRAP) -> list[str]:
    out, line = [], ""
    for word in text.split(" "):
        while len(word) > width:  # a hash or a signature: cut
            if line:
                out.append(line)
                line = ""
            out.append(word[:width])
            word = word[width:]
        if len(line) + len(word) + 1 > width and line:
            out.append(line)
            line = word
        else:
            line = f"{line} {word}" if line else word
    return [*out, line]


def _pdf_lines(r: RunReport) -> list[tuple[str, str]]:
    lines: list[tuple[str, str]] = [("h1", title(r)), ("", "")]
    for name, heads, rows in _sections(r):
        lines.append(("h2", name))
        if not rows:
            lines.append(("i", "none in this run"))
        for row in rows:
            text = f"{row[0]}: " + " | ".join(row[1:]) if not any(heads) else " | ".join(row)
            lines += [("", x) for x in _wrap(text)]
        lines.append(("", ""))
    lines.append(("i", f"Printed {_t(time.time())} from the console's run log."))
    return lines


def report_pdf(r: RunReport) -> bytes:
    """The report as an A4 PDF (text pages), its document info naming the run and outcome."""
    from matplotlib.backends.backend_pdf import PdfPages
    from matplotlib.figure import Figure

    lines = _pdf_lines(r)
    buf = io.BytesIO()
    meta = {"Title": title(r), "Subject": f"run {r.run_id} outcome {r.outcome}", "Author": "Manway console",
            "Keywords": f"manway run {r.run_id} {r.outcome}"}
    with PdfPages(buf, metadata=meta) as pdf:
        pages = [lines[i:i + LINES_PER_PAGE] for i in range(0, len(lines), LINES_PER_PAGE)] or [[]]
        for n, page in enumerate(pages, 1):
            fig = Figure(figsize=A4_IN)
            y = 0.95
            for style, text in page:
                size, weight = {"h1": (14, "bold"), "h2": (11, "bold")}.get(style, (8, "normal"))
                fig.text(0.07, y, text, fontsize=size, weight=weight, family="monospace" if not style else "sans-serif",
                         style="italic" if style == "i" else "normal", va="top")
                y -= 0.0155 if style not in ("h1", "h2") else 0.02
            fig.text(0.93, 0.03, f"run {r.run_id} · page {n}/{len(pages)}", fontsize=7, ha="right")
            pdf.savefig(fig)
    return buf.getvalue()

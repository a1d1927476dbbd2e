"""``report.html``: every run of a batch (or an evaluation) as a sortable grid of renders and scores.

The page is one self-contained file (inline style and script, no network); the images are the
runs' own ``render.png`` files, linked by relative paths, so the folder can be moved or zipped as a
whole and still opens offline.
"""

from __future__ import annotations

import html
import os
from pathlib import Path
from urllib.parse import quote

from text2mesh.io.files import write_if_changed
from text2mesh.pipeline.run.folders import ReportFolder, RunFolder

__all__ = ["report_rows", "write_report"]

_SORT_KEYS = (("id", "run"), ("mesh", "mesh"), ("target", "prompt"), ("status", "status"), ("mes", "MES"),
              ("its", "ITS"), ("similarity", "similarity"), ("final_score", "final score"), ("seconds", "time"))


def report_rows(out_dir: Path, runs: list[Path], records: list[dict | None]) -> list[dict]:
    """One row per run: what its batch record says, its settings and its ``metrics.json`` when present."""
    rows = []
    for run, record in zip(map(RunFolder, runs), records):
        record = dict(record or {})
        saved = run.read_record_or_none()
        metrics = run.read_metrics() or {}
        render = run.render
        status = record.get("status") or ("done" if saved is not None and saved.finished else "unfinished")
        final = record.get("final_score")
        if final is None and saved is not None:
            final = (saved.final_score or {}).get("mean")
        rows.append({
            "id": run.path.name,
            "mesh": Path(record.get("mesh") or (saved and saved.config.mesh) or "").name,
            "target": record.get("target") or (saved and (saved.config.prompt or saved.config.image)) or "",
            "status": status,
            "error": record.get("error") or "",
            "similarity": record.get("similarity"),
            "final_score": final,
            "seconds": record.get("seconds"),
            "mes": metrics.get("mes"),
            "its": metrics.get("its"),
            "image": quote(os.path.relpath(render, out_dir).replace(os.sep, "/")) if render.is_file() else None,
        })
    return rows


def _number(value, digits: int) -> str:
    return "" if value is None else f"{value:.{digits}f}"


def _card(row: dict) -> str:
    data = " ".join(f'data-{key.replace("_", "-")}="{html.escape(str("" if row[key] is None else row[key]))}"'
                    for key, _ in _SORT_KEYS)
    if row["image"]:
        picture = f'<img src="{html.escape(row["image"])}" alt="{html.escape(row["id"])}" width="200" height="200">'
    else:
        picture = '<div class="missing">no render</div>'
    facts = [("prompt", row["target"]), ("mesh", row["mesh"]), ("status", row["status"]),
             ("MES", _number(row["mes"], 2)), ("ITS", "" if row["its"] is None else str(row["its"])),
             ("similarity", _number(row["similarity"], 4)), ("final score", _number(row["final_score"], 4)),
             ("time", "" if row["seconds"] is None else f"{row['seconds']:.0f} s")]
    lines = "".join(f"<dt>{name}</dt><dd>{html.escape(value)}</dd>" for name, value in facts if value)
    error = f'<p class="error">{html.escape(row["error"])}</p>' if row["error"] else ""
    return (f'<figure class="run {html.escape(row["status"])}" {data}>{picture}'
            f'<figcaption><b>{html.escape(row["id"])}</b><dl>{lines}</dl>{error}</figcaption></figure>')


_STYLE = """
body{font:13px system-ui,sans-serif;margin:16px;background:#f4f4f4;color:#222}
header{display:flex;gap:12px;align-items:center;flex-wrap:wrap;margin-bottom:12px}
#grid{display:grid;grid-template-columns:repeat(auto-fill,220px);gap:10px}
figure{margin:0;background:#fff;border:1px solid #ccc;padding:9px;width:200px}
figure.failed{border-color:#c33}figure.stopped,figure.waiting{border-color:#d90}
img,.missing{display:block;width:200px;height:200px;background:#ddd}
.missing{line-height:200px;text-align:center;color:#777}
figcaption b{display:block;word-break:break-all;margin:6px 0 4px}
dl{display:grid;grid-template-columns:auto 1fr;gap:1px 6px;margin:0}dt{color:#777}dd{margin:0;word-break:break-word}
.error{color:#c33;margin:4px 0 0;word-break:break-word}
"""

# Sorting reads the data attributes (numbers as numbers, blanks last), also from the address
# (report.html#similarity-desc); once every image has loaded
# or failed, each <img> gets data-loaded and data-box (its place on the page) and <body> data-ready.
_SCRIPT = """
const grid = document.getElementById('grid');
const key = document.getElementById('key'), order = document.getElementById('order');
function value(card) { const v = card.dataset[key.value.replace(/_(.)/g, (m, c) => c.toUpperCase())] || '';
  const n = Number(v); return v === '' ? null : (isNaN(n) ? v.toLowerCase() : n); }
function sortCards() {
  const sign = order.dataset.dir === 'desc' ? -1 : 1;
  const cards = Array.from(grid.children);
  cards.sort((a, b) => { const x = value(a), y = value(b);
    if (x === null || y === null) return (x === null) - (y === null);
    return (x < y ? -1 : x > y ? 1 : 0) * sign; });
  cards.forEach(card => grid.appendChild(card)); place(); }
order.onclick = () => { order.dataset.dir = order.dataset.dir === 'desc' ? 'asc' : 'desc';
  order.textContent = order.dataset.dir === 'desc' ? 'descending' : 'ascending'; sortCards(); };
key.onchange = sortCards;
const wanted = /^#([a-z_]+?)(-desc)?$/.exec(location.hash);  // report.html#mes-desc opens sorted
if (wanted && Array.from(key.options).some(o => o.value === wanted[1])) {
  key.value = wanted[1]; if (wanted[2]) { order.dataset.dir = 'desc'; order.textContent = 'descending'; }
  sortCards(); }
function place() { for (const img of document.images) { const r = img.getBoundingClientRect();
  img.dataset.box = [r.left + scrollX, r.top + scrollY, r.width, r.height].map(Math.round).join(','); } }
Promise.all(Array.from(document.images).map(img => img.decode().then(() => img.dataset.loaded = '1',
  () => img.dataset.loaded = '0'))).then(() => { place(); document.body.dataset.ready = '1'; });
"""


def write_report(out_dir, runs: list[Path], records: list[dict | None] | None = None, note: str | None = None) -> Path:
    """Write ``out_dir/report.html`` over ``runs``; rewritten only when its content changes.

    Args:
        out_dir: the folder the page goes in; image links are relative to it.
        runs: the run folders, in the page's initial order.
        records: the batch's outcome of each run (None: only what the run folders say).
        note: a line every reader of the scores must see (e.g. that the judge is the demo encoder).
    """
    out_dir = Path(out_dir)
    rows = report_rows(out_dir, [Path(r) for r in runs], records or [None] * len(runs))
    done = sum(row["status"] == "done" for row in rows)
    failed = sum(row["status"] == "failed" for row in rows)
    scores = [row["mes"] for row in rows if row["mes"] is not None]
    mean = f", mean MES {sum(scores) / len(scores):.2f} over {len(scores)}" if scores else ""
    options = "".join(f'<option value="{k}">{label}</option>' for k, label in _SORT_KEYS)
    title = f"text2mesh report: {html.escape(out_dir.name)}"
    page = (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>{title}</title>'
            f'<style>{_STYLE}</style></head><body><header><h1>{len(rows)} runs</h1>'
            f'<span>{done} done, {failed} failed{mean}</span><label>sort by <select id="key">{options}</select></label>'
            f'<button id="order" data-dir="asc">ascending</button></header>'
            + (f'<p class="note">{html.escape(note)}</p>' if note else "") +
            f'<main id="grid">{"".join(_card(row) for row in rows)}</main><script>{_SCRIPT}</script></body></html>\n')
    path = ReportFolder(out_dir).report
    write_if_changed(path, page.encode("utf-8"))
    return path

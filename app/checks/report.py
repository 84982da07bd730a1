"""The static HTML report of ``edgedeform check --report DIR``.

``DIR/index.html`` and ``DIR/images/NAME.{baseline,actual,diff}.png``: no network, no server,
opens from ``file://``. A summary (passed, failed, errors; the command, versions, machine), a
status filter (also from the address: ``index.html#show=fail,error``), then one section per
case — failed cases first, then errors, then passes — with the baseline, the new render and the
diff picture side by side (click for full size), the figures and limits, the mesh distances,
the handle residual and the baseline notes.

The page marks each image once the browser has decoded it (``data-loaded="WxH"``, or
``"error"`` with a visible "image missing" label), which is what the tests read back from a real
headless Chromium. The folder is written all or nothing (``core.output.Outputs.add_folder``);
an existing folder is replaced only when it is empty or an earlier report (:func:`is_report`).
"""

from __future__ import annotations

import html
import shutil
from collections.abc import Sequence
from pathlib import Path
from urllib.parse import quote

GENERATOR = "edgedeform check report"
ORDER = {"fail": 0, "error": 1, "pass": 2}
LABEL = {"fail": "FAIL", "error": "ERROR", "pass": "pass"}
IMAGES = (("baseline", "baseline"), ("actual", "new render"), ("diff", "changed pixels"))

STYLE = """
:root { --fail: #b8002e; --error: #8a5a00; --pass: #1d6b35; --line: #d5d5d5; }
* { box-sizing: border-box; }
body { margin: 0; font: 15px/1.4 "DejaVu Sans", Arial, sans-serif; color: #1a1a1a;
       background: #f6f6f4; }
header { padding: 16px 24px 8px; background: #fff; border-bottom: 1px solid var(--line); }
h1 { margin: 0 0 6px; font-size: 22px; }
.counts span { display: inline-block; margin-right: 14px; font-weight: bold; }
.counts .fail { color: var(--fail); } .counts .error { color: var(--error); }
.counts .pass { color: var(--pass); }
dl.context { display: grid; grid-template-columns: max-content 1fr; gap: 2px 12px; margin: 8px 0;
             font-size: 13px; color: #444; }
dl.context dt { font-weight: bold; } dl.context dd { margin: 0; overflow-wrap: anywhere; }
nav.filter { margin: 8px 0 0; } nav.filter label { margin-right: 16px; cursor: pointer; }
main { padding: 8px 24px 24px; }
section.case { background: #fff; border: 1px solid var(--line); border-left: 6px solid;
               border-radius: 4px; margin: 12px 0; padding: 10px 14px; }
section.case.fail { border-left-color: var(--fail); }
section.case.error { border-left-color: var(--error); }
section.case.pass { border-left-color: var(--pass); }
section.case[hidden] { display: none; }
h2 { margin: 0 0 6px; font-size: 18px; }
.badge { display: inline-block; min-width: 54px; padding: 1px 6px; margin-right: 8px;
         border-radius: 3px; color: #fff; font-size: 13px; text-align: center; }
.fail .badge { background: var(--fail); } .error .badge { background: var(--error); }
.pass .badge { background: var(--pass); }
.message { margin: 4px 0; font-family: "DejaVu Sans Mono", monospace; font-size: 13px; }
table.figures { border-collapse: collapse; font-size: 13px; margin: 4px 0 8px; }
table.figures td, table.figures th { padding: 2px 10px 2px 0; text-align: left; }
table.figures td.bad { color: var(--fail); font-weight: bold; }
.images { display: grid; grid-template-columns: repeat(auto-fit, minmax(260px, 1fr)); gap: 10px; }
figure { margin: 0; } figure img { width: 100%; height: auto; display: block;
                                   border: 1px solid var(--line); background: #fff; }
figcaption { font-size: 13px; color: #444; margin-top: 2px; }
.missing { display: none; color: var(--fail); font-weight: bold; }
img[data-loaded="error"] + .missing { display: block; }
ul.notes { margin: 4px 0 8px; padding-left: 20px; font-size: 13px; color: #5a4a00; }
"""

SCRIPT = """
for (const img of document.querySelectorAll("img")) {
  const mark = () => { img.dataset.loaded = img.naturalWidth ? img.naturalWidth + "x" +
                                            img.naturalHeight : "error"; };
  if (img.complete) { mark(); } else { img.addEventListener("load", mark);
                                       img.addEventListener("error", mark); }
}
const boxes = document.querySelectorAll("nav.filter input");
const apply = () => {
  const shown = new Set([...boxes].filter(b => b.checked).map(b => b.value));
  for (const s of document.querySelectorAll("section.case")) {
    s.hidden = !shown.has(s.dataset.status);
  }
};
for (const b of boxes) { b.addEventListener("change", apply); }
// index.html#show=fail,error opens with only those shown (a link to the failures).
const wanted = location.hash.match(/^#show=([a-z,]+)$/);
if (wanted) {
  const keep = new Set(wanted[1].split(","));
  for (const b of boxes) { b.checked = keep.has(b.value); }
}
apply();
"""


def is_report(folder: Path) -> bool:
    """True when ``folder`` holds an earlier report and nothing else (so it may be replaced)."""
    index = folder / "index.html"
    try:
        if GENERATOR not in index.read_text(encoding="utf-8", errors="replace")[:2000]:
            return False
        for entry in folder.iterdir():
            if entry.name == "index.html":
                continue
            if entry.name != "images" or not entry.is_dir() or entry.is_symlink():
                return False
            if any(not (p.is_file() and p.suffix == ".png") for p in entry.iterdir()):
                return False
    except OSError:
        return False
    return True


def _number(value: float | None, fmt: str) -> str:
    return "–" if value is None else format(value, fmt)


def _figures(result) -> str:
    rows = []
    if result.changed is not None:
        rows.append(("changed pixels", f"{result.changed:.4f} %", f"≤ {result.max_changed:g} %",
                     result.changed > result.max_changed))  # fmt: skip
        rows.append(("largest changed area", f"{result.region:.4f} %",
                     f"≤ {result.max_region:g} %", result.region > result.max_region))  # fmt: skip
    if result.max_distance is not None:
        rows.append(("vertex distance, max / diagonal", _number(result.max_distance, ".3g"),
                     f"≤ {result.mesh_tolerance:g}", result.mesh_failed))  # fmt: skip
        rows.append(("vertex distance, mean / diagonal", _number(result.mean_distance, ".3g"),
                     "", False))  # fmt: skip
    if result.handle_residual is not None:
        rows.append((f"handle residual, max / diagonal ({result.handles} handles)",
                     _number(result.handle_residual, ".3g"), "", False))  # fmt: skip
    if result.camera:
        rows.append(("camera, size", f"{result.camera}, {result.size[0]} × {result.size[1]}", "",
                     False))  # fmt: skip
    rows.append(("time", f"{result.seconds:.1f} s", "", False))
    bad_cell = ' class="bad"'
    cells = "".join(
        f"<tr><th>{html.escape(a)}</th><td{bad_cell if bad else ''}>{html.escape(b)}"
        f"</td><td>{html.escape(c)}</td></tr>"
        for a, b, c, bad in rows
    )
    return f'<table class="figures">{cells}</table>'


def _section(result, images: dict[str, str], sizes: dict[str, tuple[int, int]]) -> str:
    name = html.escape(result.name)
    parts = [f'<section class="case {result.status}" id="case-{quote(result.name)}" '
             f'data-status="{result.status}" data-name="{name}">',
             f'<h2><span class="badge">{LABEL.get(result.status, result.status)}</span>'
             f'{name}</h2>']  # fmt: skip
    if result.message:
        parts.append(f'<p class="message">{html.escape(result.message)}</p>')
    if result.updated:
        parts.append(f'<p class="message">baseline updated: '
                     f'{html.escape(", ".join(result.updated))}</p>')  # fmt: skip
    if result.status != "error":
        parts.append(_figures(result))
    if result.notes:
        parts.append("<ul class=\"notes\">" + "".join(f"<li>{html.escape(n)}</li>"
                                                      for n in result.notes) + "</ul>")
    if images:
        figures = []
        for role, caption in IMAGES:
            if role in images:
                src = html.escape(images[role])
                width, height = sizes.get(role, (None, None))
                size = f' width="{width}" height="{height}"' if width else ""
                figures.append(
                    f'<figure><a href="{src}"><img src="{src}" alt="{caption} of {name}" '
                    f'data-role="{role}"{size}><span class="missing">image missing</span></a>'
                    f"<figcaption>{caption}</figcaption></figure>"
                )
        parts.append(f'<div class="images">{"".join(figures)}</div>')
    parts.append("</section>")
    return "\n".join(parts)


def report_html(results: Sequence, images: dict[str, dict[str, str]],
                context: dict[str, str], sizes: dict | None = None) -> str:  # fmt: skip
    """The page: ``images[name][role]`` are paths relative to the page, ``sizes[name][role]``
    their (width, height), so the layout is right before the pictures arrive."""
    sizes = sizes or {}
    counts = {s: sum(r.status == s for r in results) for s in ("fail", "error", "pass")}
    title = f"edgedeform check: {counts['fail']} failed, {counts['error']} errors, " \
            f"{counts['pass']} passed"  # fmt: skip
    context_rows = "".join(f"<dt>{html.escape(k)}</dt><dd>{html.escape(v)}</dd>"
                           for k, v in context.items())  # fmt: skip
    boxes = "".join(
        f'<label><input type="checkbox" value="{s}" checked> {LABEL[s].lower()} '
        f"({counts[s]})</label>" for s in ("fail", "error", "pass")
    )
    ordered = sorted(results, key=lambda r: (ORDER.get(r.status, 1), r.name))
    sections = "\n".join(_section(r, images.get(r.name, {}), sizes.get(r.name, {}))
                         for r in ordered)  # fmt: skip
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="generator" content="{GENERATOR}">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{html.escape(title)}</title>
<style>{STYLE}</style>
</head>
<body>
<header>
<h1>Regression check</h1>
<p class="counts"><span class="fail">{counts['fail']} failed</span><span class="error">\
{counts['error']} errors</span><span class="pass">{counts['pass']} passed</span></p>
<dl class="context">{context_rows}</dl>
<nav class="filter">show: {boxes}</nav>
</header>
<main>
{sections}
</main>
<script>{SCRIPT}</script>
</body>
</html>
"""


def write_report(folder: Path, plans: Sequence, context: dict[str, str]) -> None:
    """Fill ``folder`` (a fresh temporary folder) with the report of ``plans``
    (``app.checks.regression.Planned``): the page and copies of each case's images."""
    from edgedeform.app.checks.images import read_png

    images: dict[str, dict[str, str]] = {}
    sizes: dict[str, dict[str, tuple[int, int]]] = {}
    (folder / "images").mkdir()
    for plan in plans:
        name = plan.result.name
        for role, source in (("baseline", "baseline"), ("actual", "render"), ("diff", "diff")):
            path = plan.files.get(source)
            if path is not None:
                target = folder / "images" / f"{name}.{role}.png"
                shutil.copyfile(path, target)
                images.setdefault(name, {})[role] = "images/" + quote(target.name)
                sizes.setdefault(name, {})[role] = read_png(target).size
    text = report_html([p.result for p in plans], images, context, sizes)
    (folder / "index.html").write_text(text, encoding="utf-8")

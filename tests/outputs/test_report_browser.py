"""Each bundled report (report.html per problem, the batch's index.html) rendered by a real
headless browser, Chromium from the system's packages (``.ci/run`` installs it, so CI always
runs these; elsewhere they are skipped, saying so), and checked for layout errors:

- nothing outside its box: every element within its parent's width (unless the parent scrolls
  or clips on purpose), every part of a figure within the figure, the page no wider than the
  window (1280 px);
- no empty section: every ``<h2>`` is followed, before the next, by a table with a data row, a
  figure, a list item or a paragraph other than a note;
- no "nan" anywhere in the page's text.

The browser is driven without a Python dependency: the page is copied with a script that runs
the checks on ``load`` and writes their findings into the page as JSON, and ``chromium
--headless --dump-dom`` prints the page after it ran. The report's own HTML is unchanged
otherwise (it has no script of its own).
"""

from __future__ import annotations

import html as html_module
import json
import os
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

BROWSER = next((p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome"))
                if p is not None), None)
WIDTH, HEIGHT = 1280, 900
"""The window the pages are laid out in (px): a laptop's."""
PAGES = ("arm", "base", "base_centre", "base_yaw", "force", "zero_pose", "index")

pytestmark = [
    pytest.mark.slow,  # one browser per page, about 1 s on a quiet machine and 7 s on a busy one
    pytest.mark.skipif(BROWSER is None and not os.environ.get("CI"),
                       reason="no Chromium on this machine (apt-get install chromium; .ci/run "
                       "installs it)"),
]

CHECKS = r"""
(() => {
  const out = {width: document.documentElement.clientWidth,
               scrollWidth: document.documentElement.scrollWidth, outside: [], empty: [],
               nan: []};
  const TOLERANCE = 1;  // px: sub-pixel rounding of borders and text
  const name = (e) => {
    let s = e.tagName.toLowerCase();
    const cls = e.getAttribute("class");
    if (cls) s += "." + cls.trim().split(/\s+/).join(".");
    const text = (e.textContent || "").trim().replace(/\s+/g, " ").slice(0, 40);
    return text ? `${s} "${text}"` : s;
  };
  if (out.scrollWidth > out.width + TOLERANCE) {
    out.outside.push(`the page: ${out.scrollWidth} px wide in a ${out.width} px window`);
  }
  for (const e of document.body.querySelectorAll("*")) {
    if (e.tagName === "SCRIPT") continue;
    const r = e.getBoundingClientRect();
    if (r.width === 0 && r.height === 0) continue;  // not rendered
    const svg = e.ownerSVGElement;
    if (svg) {  // a figure's part: within the figure on all four sides (the rest is clipped)
      const b = svg.getBoundingClientRect();
      const over = Math.max(b.left - r.left, r.right - b.right, b.top - r.top,
                            r.bottom - b.bottom);
      if (over > TOLERANCE) {
        out.outside.push(`${name(e)} sticks out of its figure by ${over.toFixed(1)} px`);
      }
      continue;
    }
    const p = e.parentElement;
    if (p === null || p === document.body.parentElement) continue;
    if (getComputedStyle(p).overflowX !== "visible") continue;  // scrolls or clips on purpose
    const b = p.getBoundingClientRect();
    const over = Math.max(b.left - r.left, r.right - b.right);
    if (over > TOLERANCE) {
      out.outside.push(`${name(e)} sticks out of ${p.tagName.toLowerCase()} by ` +
                       `${over.toFixed(1)} px`);
    }
  }
  for (const h of document.body.querySelectorAll("h2")) {
    let content = false;
    for (let n = h.nextElementSibling; n && n.tagName !== "H2"; n = n.nextElementSibling) {
      if (n.tagName === "SCRIPT") continue;
      const some = (sel) => n.matches(sel) || n.querySelector(sel) !== null;
      const text = n.tagName === "P" && !n.classList.contains("note") && n.textContent.trim();
      if (some("td") || some("svg") || some("li") || text) { content = true; break; }
    }
    if (!content) out.empty.push(h.textContent.trim());
  }
  out.nan = document.body.innerText.match(/.{0,40}\bnan\b.{0,20}/gi) || [];
  const pre = document.createElement("pre");
  pre.id = "layout-check";
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
})();
"""
FINDINGS = re.compile(r'<pre id="layout-check">(.*?)</pre>', re.S)

KNOWN: dict[tuple[str, str], str] = {}
"""The checks that fail today, each for a reason that is the report's content, not its
layout machinery (none since issue 30's report content); every other check must pass."""


def render(page: Path, folder: Path) -> dict[str, Any]:
    """``page`` laid out by Chromium in a WIDTH x HEIGHT window: the checks' findings."""
    html = page.read_text(encoding="utf-8")
    assert html.count("</body>") == 1 and "<script" not in html, page
    checked = folder / "page.html"
    checked.write_text(html.replace(
        "</body>", f'<script>window.addEventListener("load", () => {{{CHECKS}}});</script>'
        "</body>"), encoding="utf-8")
    assert BROWSER is not None, "CI runs this test: .ci/run installs Chromium"
    proc = subprocess.run(
        [BROWSER, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
         "--no-default-browser-check", "--disable-extensions",
         f"--user-data-dir={folder / 'profile'}", f"--window-size={WIDTH},{HEIGHT}",
         "--dump-dom", checked.as_uri()],
        capture_output=True, text=True, timeout=180, check=False,
    )
    found = FINDINGS.search(proc.stdout)
    assert proc.returncode == 0 and found is not None, proc.stderr[-2000:]
    findings: dict[str, Any] = json.loads(html_module.unescape(found.group(1)))
    return findings


@pytest.mark.parametrize("name", PAGES)
def test_each_bundled_report_lays_out_in_a_browser(
        name: str, bundled_solved: tuple[Path, dict[str, Any]], tmp_path: Path) -> None:
    out = bundled_solved[0]
    page = out / "index.html" if name == "index" else out / name / "report.html"
    findings = render(page, tmp_path)
    assert WIDTH - 30 <= findings["width"] <= WIDTH  # the window, less a scroll bar
    failed = {check: findings[check] for check in ("outside", "empty", "nan") if findings[check]}
    unexpected = {c: f for c, f in failed.items() if (name, c) not in KNOWN}
    assert not unexpected, f"{page}: {unexpected}"
    known = [KNOWN[name, c] for c in failed]
    if known:
        pytest.xfail("; ".join(known) + f" (found: {failed})")


def test_the_checks_find_planted_layout_errors(tmp_path: Path) -> None:
    """The checks on a page with one error of each kind, and its look-alikes that are not
    errors (a box that scrolls, a section with a table row, a word containing "nan")."""
    page = tmp_path / "planted.html"
    page.write_text(
        '<!DOCTYPE html>\n<html><head><meta charset="utf-8"><style>body{margin:0}</style>'
        "</head><body>"
        '<h2>Empty</h2><p class="note">only a note</p>'
        "<h2>Full</h2><table><tr><td>1</td></tr></table><p>Finance: 0.5 +- nan mm</p>"
        '<div style="width:200px"><div style="width:450px">wide</div></div>'
        '<div style="width:200px;overflow-x:auto"><div style="width:450px">scrolls</div></div>'
        '<svg width="100" height="50"><circle cx="50" cy="0" r="5"/></svg>'
        '<div style="width:1500px">page</div>'
        "</body></html>\n", encoding="utf-8")
    (tmp_path / "render").mkdir()
    findings = render(page, tmp_path / "render")
    window = findings["width"]
    assert findings["empty"] == ["Empty"]
    assert findings["nan"] == ["Finance: 0.5 +- nan mm"]
    assert findings["outside"] == [
        f"the page: 1500 px wide in a {window} px window",
        'div "wide" sticks out of div by 250.0 px',
        "circle sticks out of its figure by 5.0 px",
        f'div "page" sticks out of body by {1500 - window:.1f} px',
    ]

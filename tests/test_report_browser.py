"""The committed report page in a real browser: what a reader of ``report/index.html`` gets.

Headless Chromium opens a copy of the page with a small checking script added; the script reports
every image that did not load, any raw LaTeX left in the visible text, any number that wraps over
two lines at an 820 px wide window, and math that rendered empty. A second run saves a screenshot
(``$PAPERKIT_SCREENSHOTS``, default ``<tmp>/paperkit-screenshots``).

The browser is ``$PAPERKIT_BROWSER`` or the first of chromium, chromium-browser, google-chrome on
PATH. Without one the test is skipped with a message saying how to enable it, unless ``$CI`` is set:
then it fails (``.ci/run`` installs Chromium from the system's packages when it is missing).
``$PAPERKIT_REPORT_ROOT`` points it at the ``report/`` of another directory (e.g. a smoke run's
``$PAPERKIT_OUTPUT``).
"""

from __future__ import annotations

import html
import json
import os
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGE = Path(os.environ.get("PAPERKIT_REPORT_ROOT", ROOT)) / "report" / "index.html"
WIDTH = 820
BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
ENABLE = ("install a headless Chromium (Debian/Ubuntu: `sudo apt-get install chromium`) or set "
          "PAPERKIT_BROWSER=/path/to/chrome, then rerun `make test`")

_CHECK = r"""<script>
window.addEventListener("load", () => {
  const visible = (n) => n.parentElement && !n.parentElement.closest("code,pre,script,style");
  const imgs = [...document.images].map(i => ({alt: i.alt.slice(0, 60), ok: i.complete && i.naturalWidth > 0}));
  const texts = [];
  const walker = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
  const num = /[−-]?\d+(?:[.,]\d+)*(?:\s*±\s*\d+(?:\.\d+)?)?/g;
  const wrapped = [];
  while (walker.nextNode()) {
    const n = walker.currentNode;
    if (!visible(n)) continue;
    texts.push(n.data);
    for (const m of n.data.matchAll(num)) {
      const r = document.createRange();
      r.setStart(n, m.index); r.setEnd(n, m.index + m[0].length);
      const tops = new Set([...r.getClientRects()].filter(q => q.width > 0).map(q => Math.round(q.top)));
      if (tops.size > 1) wrapped.push(m[0]);
    }
  }
  const text = texts.join(" ");
  const tex = [...text.matchAll(/\\[A-Za-z]+|[_^]\{|[A-Za-z]\^[A-Za-z0-9]|\$[^$\s][^$]*\$/g)]
    .map(m => text.slice(Math.max(0, m.index - 40), m.index + 40));
  const math = [...document.querySelectorAll("svg.math")];
  const emptyMath = math.filter(s => { const b = s.getBoundingClientRect(); return !(b.width > 0 && b.height > 0); }).length;
  const out = document.createElement("pre");
  out.id = "paperkit-check";
  out.textContent = JSON.stringify({imgs, tex, wrapped, math: math.length, emptyMath,
                                    height: document.documentElement.scrollHeight});
  document.body.appendChild(out);
});
</script>"""


def _browser() -> str | None:
    explicit = os.environ.get("PAPERKIT_BROWSER")
    if explicit:
        return explicit if shutil.which(explicit) or Path(explicit).exists() else None
    return next((b for b in map(shutil.which, BROWSERS) if b), None)


@pytest.fixture(scope="module")
def browser():
    b = _browser()
    if b is None:
        if os.environ.get("CI"):
            pytest.fail("CI is set but no headless Chromium was found (.ci/run installs it): " + ENABLE)
        pytest.skip("the browser test of report/index.html needs Chromium: " + ENABLE)
    return b


def _run(browser: str, *args, timeout: float = 60) -> subprocess.CompletedProcess:
    cmd = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--no-first-run",
           "--disable-extensions", "--mute-audio", f"--user-data-dir={tempfile.mkdtemp(prefix='paperkit-chrome-')}", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def checked(browser, tmp_path_factory):
    """The checking script's findings on a copy of the page, and the browser's wall time."""
    assert PAGE.exists(), f"{PAGE} is missing: `make report` writes it"
    page = PAGE.read_text(encoding="utf-8")
    assert "</body>" in page
    copy = tmp_path_factory.mktemp("page") / "index.html"
    copy.write_text(page.replace("</body>", _CHECK + "</body>", 1), encoding="utf-8")
    t0 = time.perf_counter()
    out = _run(browser, f"--window-size={WIDTH},1000", "--virtual-time-budget=15000", "--dump-dom", copy.as_uri())
    m = re.search(r'<pre id="paperkit-check">(.*?)</pre>', out.stdout, re.S)
    assert m, f"the checking script did not report (exit {out.returncode}): {out.stderr[-2000:]}"
    return json.loads(html.unescape(m.group(1))), copy, time.perf_counter() - t0


def test_every_image_loads(checked):
    """Every figure is an image the browser decodes (a base64 PNG inside the page)."""
    found, _, _ = checked
    assert found["imgs"], "the page has no image"
    assert [i["alt"] for i in found["imgs"] if not i["ok"]] == []


def test_no_raw_latex_is_visible(checked):
    """No TeX command, brace group, caret or $…$ in the text a reader sees; the math rendered, none of it empty."""
    found, _, _ = checked
    assert found["tex"] == [], "raw LaTeX on the page: " + " | ".join(found["tex"][:8])
    assert found["math"] > 0 and found["emptyMath"] == 0


def test_no_number_wraps_at_820px(checked):
    """At an 820 px wide window no number (nor 'mean ± half-width') breaks over two lines."""
    found, _, _ = checked
    assert found["wrapped"] == [], "numbers broken over lines: " + ", ".join(found["wrapped"][:12])


def test_screenshot(browser, checked):
    """A screenshot of the page as a reader sees it at 820 px (the top 16000 px of a long page)."""
    found, copy, elapsed = checked
    shots = Path(os.environ.get("PAPERKIT_SCREENSHOTS", Path(tempfile.gettempdir()) / "paperkit-screenshots"))
    shots.mkdir(parents=True, exist_ok=True)
    png = shots / "report.png"
    png.unlink(missing_ok=True)
    height = int(min(max(found["height"], 1000), 16000))
    t0 = time.perf_counter()
    out = _run(browser, f"--window-size={WIDTH},{height}", "--virtual-time-budget=5000", f"--screenshot={png}",
               PAGE.resolve().as_uri())
    assert png.exists() and png.stat().st_size > 10_000, out.stderr[-2000:]
    print(f"screenshot {png} ({WIDTH}×{height} px); browser {elapsed + time.perf_counter() - t0:.1f} s")

"""Open every page of a built book in headless Chromium and fail on what a reader would see broken.

    python scripts/browser_check.py _build/html [--screenshots _build/screenshots] [--pages 'notebooks/*']

(`make browser-check` runs it; it is not part of CI.) The book is served from a local HTTP server
(fonts and MathJax components do not load from file:// origins) and driven over the Chrome DevTools
Protocol with tornado's websocket client (tornado ships with Jupyter), so nothing beyond Debian's
``chromium`` package is needed. For each page, at 1280 px and at a 390 px phone width:

* console errors: ``console.error``, uncaught exceptions, failed loads (404s, blocked requests);
* unrendered math: a page with math (``.math`` elements) where MathJax produced no ``mjx-container``
  for some of them, or raw ``$$``, ``\\(``, ``\\[`` left in the text outside code;
* broken images: ``<img>`` elements that finished loading with no pixels;
* error outputs: notebook cells that rendered a traceback or an error on stderr;
* horizontal overflow: the page is wider than the window (a clipped figure or equation); reported,
  and an error with ``--strict-width``.

A full-page screenshot of each page and width lands in ``--screenshots`` (PNG). Exit status 1 when
any page has a problem, with one line per problem.
"""
from __future__ import annotations

import argparse
import asyncio
import base64
import fnmatch
import functools
import http.server
import json
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

WIDTHS = {"desktop": (1280, 900, False), "phone": (390, 844, True)}
MAX_SHOT_HEIGHT = 12_000

# Runs in the page after load and after MathJax's startup promise: a JSON summary of what is wrong.
PAGE_PROBE = r"""
(() => {
  const maths = [...document.querySelectorAll('.math')];
  const unrenderedMath = maths.filter(m => !m.querySelector('mjx-container')).length;
  const body = document.querySelector('main') || document.body;
  const clone = body.cloneNode(true);
  clone.querySelectorAll('pre, code, script, style, mjx-container, textarea, .highlight').forEach(e => e.remove());
  const text = clone.innerText || clone.textContent || '';
  const raw = [];
  for (const token of ['$$', '\\(', '\\[', '\\begin{']) {
    const i = text.indexOf(token);
    if (i >= 0) raw.push(text.slice(Math.max(0, i - 30), i + 40).replace(/\s+/g, ' '));
  }
  const broken = [...document.images].filter(i => i.complete && i.naturalWidth === 0 && i.getAttribute('src'))
                                     .map(i => i.getAttribute('src'));
  const errors = [...document.querySelectorAll('.output.traceback, .output.error, .cell_output .traceback')]
                   .map(e => (e.innerText || '').slice(0, 160));
  const stderr = [...document.querySelectorAll('.output.stderr')].map(e => (e.innerText || '').trim());
  const doc = document.documentElement;
  const wide = [...document.querySelectorAll('main img, main svg, main table, main mjx-container, main pre')]
      .filter(e => e.getBoundingClientRect().right > window.innerWidth + 1 && !e.closest('.pst-scrollable-table-container, .math, .highlight, .cell_output .output'))
      .map(e => e.tagName.toLowerCase() + (e.getAttribute('src') ? ' ' + e.getAttribute('src') : ''));
  return JSON.stringify({
    math: maths.length, mathjax: document.querySelectorAll('mjx-container').length, unrenderedMath, raw,
    broken, errors,
    stderrErrors: stderr.filter(s => /Traceback|Error|Exception/.test(s)).map(s => s.slice(0, 160)),
    stderrOther: stderr.filter(s => s && !/Traceback|Error|Exception/.test(s)).length,
    overflow: doc.scrollWidth > window.innerWidth + 1 ? doc.scrollWidth : 0, wide: wide.slice(0, 5),
    height: Math.max(doc.scrollHeight, document.body.scrollHeight),
  });
})()
"""


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


def serve(root: Path) -> tuple[http.server.ThreadingHTTPServer, str]:
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_Quiet, directory=str(root)))
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server, f"http://127.0.0.1:{server.server_address[1]}/"


def find_chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        if shutil.which(name):
            return shutil.which(name)
    raise SystemExit("no chromium found: install Debian's package (`apt-get install chromium`) or run `make browser-check`")


def start_chromium(binary: str, profile: str) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([binary, "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                             "--no-first-run", "--no-default-browser-check", "--hide-scrollbars",
                             "--remote-debugging-port=0", f"--user-data-dir={profile}", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while time.time() < deadline:
        line = proc.stderr.readline()
        m = re.search(r"DevTools listening on (ws://\S+)", line)
        if m:
            threading.Thread(target=lambda: [None for _ in proc.stderr], daemon=True).start()  # drain
            return proc, m.group(1)
        if proc.poll() is not None:
            break
    proc.kill()
    raise SystemExit("chromium did not start (no DevTools endpoint within 60 s)")


class CDP:
    """A minimal Chrome DevTools Protocol session over one websocket (flattened target sessions)."""

    def __init__(self, ws):
        self.ws, self.next_id, self.pending, self.events = ws, 0, {}, []
        self.reader = asyncio.ensure_future(self._read())

    @classmethod
    async def connect(cls, url: str) -> "CDP":
        from tornado.websocket import websocket_connect
        return cls(await websocket_connect(url, max_message_size=256 * 1024 * 1024))

    async def _read(self):
        while True:
            msg = await self.ws.read_message()
            if msg is None:
                return
            data = json.loads(msg)
            if "id" in data and data["id"] in self.pending:
                self.pending.pop(data["id"]).set_result(data)
            else:
                self.events.append(data)

    async def send(self, method: str, session: str | None = None, timeout: float = 60, **params):
        self.next_id += 1
        fut = asyncio.get_running_loop().create_future()
        self.pending[self.next_id] = fut
        msg = {"id": self.next_id, "method": method, "params": params}
        if session:
            msg["sessionId"] = session
        await self.ws.write_message(json.dumps(msg))
        data = await asyncio.wait_for(fut, timeout)
        if "error" in data:
            raise RuntimeError(f"{method}: {data['error']}")
        return data.get("result", {})

    async def wait_event(self, method: str, session: str, timeout: float) -> bool:
        deadline = time.time() + timeout
        while time.time() < deadline:
            if any(e.get("method") == method and e.get("sessionId") == session for e in self.events):
                return True
            await asyncio.sleep(0.05)
        return False


def console_errors(events: list[dict], session: str) -> list[str]:
    out = []
    for e in events:
        if e.get("sessionId") != session:
            continue
        p = e.get("params", {})
        if e.get("method") == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            out.append("console.error: " + " ".join(str(a.get("value", a.get("description", ""))) for a in p.get("args", []))[:200])
        elif e.get("method") == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            out.append("uncaught: " + (d.get("exception", {}).get("description") or d.get("text", ""))[:200])
        elif e.get("method") == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            entry = p["entry"]
            if entry.get("url", "").endswith("/favicon.ico"):
                continue  # the browser asks for it on its own; the book has no favicon
            out.append(f"{entry.get('source', 'log')}: {entry.get('text', '')[:160]} {entry.get('url', '')}".strip())
    return out


async def check_page(cdp: CDP, url: str, name: str, shots: Path | None, timeout: float, strict_width: bool) -> list[str]:
    problems = []
    for label, (width, height, mobile) in WIDTHS.items():
        target = (await cdp.send("Target.createTarget", url="about:blank"))["targetId"]
        session = (await cdp.send("Target.attachToTarget", targetId=target, flatten=True))["sessionId"]
        try:
            for domain in ("Page", "Runtime", "Log"):
                await cdp.send(f"{domain}.enable", session)
            await cdp.send("Emulation.setDeviceMetricsOverride", session, width=width, height=height,
                           deviceScaleFactor=1, mobile=mobile)
            await cdp.send("Page.navigate", session, url=url)
            if not await cdp.wait_event("Page.loadEventFired", session, timeout):
                problems.append(f"{name} [{label}]: no load event within {timeout:g} s")
                continue
            await cdp.send("Runtime.evaluate", session, timeout=timeout + 5, awaitPromise=True, expression=(
                "(async () => { const t0 = Date.now(); while (!(window.MathJax && MathJax.startup && MathJax.startup.promise)"
                " && document.querySelector('.math') && Date.now() - t0 < 10000) await new Promise(r => setTimeout(r, 100));"
                " if (window.MathJax && MathJax.startup && MathJax.startup.promise) await MathJax.startup.promise;"
                " await new Promise(r => setTimeout(r, 300)); return true })()"))
            probe = json.loads((await cdp.send("Runtime.evaluate", session, expression=PAGE_PROBE,
                                               returnByValue=True))["result"]["value"])
            where = f"{name} [{label}]"
            problems += [f"{where}: {e}" for e in console_errors(cdp.events, session)]
            if probe["math"] and (probe["unrenderedMath"] or not probe["mathjax"]):
                problems.append(f"{where}: {probe['unrenderedMath']} of {probe['math']} math elements not rendered by MathJax")
            problems += [f"{where}: raw math in the text: ...{r}..." for r in probe["raw"]]
            problems += [f"{where}: broken image {src}" for src in probe["broken"]]
            problems += [f"{where}: error output: {e}" for e in probe["errors"] + probe["stderrErrors"]]
            if probe["overflow"] and (strict_width or label == "desktop"):
                problems.append(f"{where}: page is {probe['overflow']} px wide in a {width} px window ({probe['wide']})")
            if shots is not None:
                full = min(int(probe["height"]), MAX_SHOT_HEIGHT)
                await cdp.send("Emulation.setDeviceMetricsOverride", session, width=width, height=max(full, height),
                               deviceScaleFactor=1, mobile=mobile)
                await asyncio.sleep(0.2)
                shot = await cdp.send("Page.captureScreenshot", session, format="png", timeout=120)
                path = shots / label / (name.replace("/", "__").removesuffix(".html") + ".png")
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(base64.b64decode(shot["data"]))
            print(f"  {where}: math {probe['math']} (MathJax {probe['mathjax']}), images ok, "
                  f"{probe['stderrOther']} stderr note(s)", flush=True)
        finally:
            await cdp.send("Target.closeTarget", targetId=target)
            cdp.events = [e for e in cdp.events if e.get("sessionId") != session]
    return problems


async def run(tree: Path, pages: list[str], shots: Path | None, timeout: float, strict_width: bool) -> list[str]:
    server, base = serve(tree)
    profile = tempfile.mkdtemp(prefix="roser-chromium-")
    proc, ws_url = start_chromium(find_chromium(), profile)
    problems = []
    try:
        cdp = await CDP.connect(ws_url)
        for name in pages:
            problems += await check_page(cdp, base + name, name, shots, timeout, strict_width)
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        server.shutdown()
        shutil.rmtree(profile, ignore_errors=True)
    return problems


def book_pages(tree: Path, pattern: str | None) -> list[str]:
    skip = ("_static/", "_sources/", "_images/", "_downloads/", "reports/")
    pages = sorted(p.relative_to(tree).as_posix() for p in tree.rglob("*.html"))
    pages = [p for p in pages if not p.startswith(skip)]
    return [p for p in pages if pattern is None or fnmatch.fnmatch(p, pattern)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("tree", type=Path, help="a built book's HTML folder (with index.html)")
    ap.add_argument("--screenshots", type=Path, default=Path("_build/screenshots"))
    ap.add_argument("--no-screenshots", action="store_true")
    ap.add_argument("--pages", default=None, help="only pages matching this glob (e.g. 'notebooks/*')")
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per page load")
    ap.add_argument("--strict-width", action="store_true", help="also fail on horizontal overflow at phone width")
    args = ap.parse_args(argv)
    if not (args.tree / "index.html").is_file():
        ap.error(f"{args.tree} has no index.html: build the book first (make book)")
    pages = book_pages(args.tree, args.pages)
    if not pages:
        ap.error(f"no pages in {args.tree} match {args.pages!r}")
    shots = None if args.no_screenshots else args.screenshots
    print(f"checking {len(pages)} pages of {args.tree} at {', '.join(f'{w[0]} px' for w in WIDTHS.values())}")
    start = time.time()
    problems = asyncio.run(run(args.tree, pages, shots, args.timeout, args.strict_width))
    print(f"\n{len(pages)} pages in {time.time() - start:.0f} s; screenshots: {shots or 'none'}")
    if problems:
        print(f"{len(problems)} problem(s):")
        print("\n".join(f"  {p}" for p in problems))
        return 1
    print("no problems found")
    return 0


if __name__ == "__main__":
    sys.exit(main())

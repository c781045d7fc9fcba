"""The report pages in a real browser: headless Chromium (Debian's ``chromium``) loads each page
from a loopback HTTP server; no console error, no failed request, every image decodes and
every link resolves.

Chromium is driven through the DevTools protocol (``--remote-debugging-port``) by the small
standard-library websocket client below, so nothing is downloaded at test time. Without a
``chromium`` on PATH the test is skipped and says why; ``.ci/run`` installs it, so in CI it runs.
"""

from __future__ import annotations

import base64
import functools
import http.server
import json
import os
import shutil
import socket
import struct
import subprocess
import threading
import time
import urllib.parse
import urllib.request
from pathlib import Path

import pytest

from lightloop import cli

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--mute-audio", "--remote-debugging-port=0"]

pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed here (Debian "
                                "package 'chromium'; .ci/run installs it), so the report pages are "
                                "not loaded in a browser")


# ---------------------------------------------------------------------------------------
# a minimal websocket client (RFC 6455: client frames masked, text frames) for DevTools
# ---------------------------------------------------------------------------------------
class WebSocket:
    def __init__(self, url: str, timeout: float = 30.0):
        u = urllib.parse.urlparse(url)
        self.sock = socket.create_connection((u.hostname, u.port), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET {u.path} HTTP/1.1\r\nHost: {u.hostname}:{u.port}\r\n"
                           "Upgrade: websocket\r\nConnection: Upgrade\r\n"
                           f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(1)
            if not chunk:
                raise ConnectionError("DevTools closed the websocket handshake")
            head += chunk
        if b" 101 " not in head.split(b"\r\n", 1)[0]:
            raise ConnectionError(f"DevTools refused the websocket: {head[:200]!r}")

    def _read(self, n: int) -> bytes:
        buf = b""
        while len(buf) < n:
            chunk = self.sock.recv(n - len(buf))
            if not chunk:
                raise ConnectionError("DevTools closed the websocket")
            buf += chunk
        return buf

    def send(self, text: str) -> None:
        data = text.encode()
        n = len(data)
        head = bytes([0x81])
        if n < 126:
            head += bytes([0x80 | n])
        elif n < 65536:
            head += bytes([0x80 | 126]) + struct.pack("!H", n)
        else:
            head += bytes([0x80 | 127]) + struct.pack("!Q", n)
        mask = os.urandom(4)
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    def recv(self) -> str:
        parts = []
        while True:
            b0, b1 = self._read(2)
            op, n = b0 & 0x0F, b1 & 0x7F
            if n == 126:
                n = struct.unpack("!H", self._read(2))[0]
            elif n == 127:
                n = struct.unpack("!Q", self._read(8))[0]
            payload = self._read(n)
            if op == 0x8:
                raise ConnectionError("DevTools closed the websocket")
            if op == 0x9:  # ping: answer, keep reading
                continue
            parts.append(payload)
            if b0 & 0x80:
                return b"".join(parts).decode()

    def close(self) -> None:
        self.sock.close()


class DevTools:
    """Calls (``call``) and events (collected in ``events``) over one browser websocket."""

    def __init__(self, url: str):
        self.ws = WebSocket(url)
        self.next_id = 0
        self.events: list[dict] = []

    def call(self, method: str, params: dict | None = None, session: str | None = None,
             timeout: float = 60.0) -> dict:
        self.next_id += 1
        msg = {"id": self.next_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        self.ws.send(json.dumps(msg))
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = json.loads(self.ws.recv())
            if m.get("id") == self.next_id:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m.get("result", {})
            self.events.append(m)
        raise TimeoutError(method)

    def wait_for(self, method: str, timeout: float = 60.0) -> dict:
        end = time.monotonic() + timeout
        for e in self.events:
            if e.get("method") == method:
                self.events.remove(e)
                return e
        self.ws.sock.settimeout(timeout)
        while time.monotonic() < end:
            m = json.loads(self.ws.recv())
            self.events.append(m)
            if m.get("method") == method:
                return m
        raise TimeoutError(method)

    def drain(self, quiet_s: float = 1.0, most_s: float = 15.0) -> None:
        """Read events until none arrives for ``quiet_s`` (the page has settled)."""
        end = time.monotonic() + most_s
        self.ws.sock.settimeout(quiet_s)
        try:
            while time.monotonic() < end:
                self.events.append(json.loads(self.ws.recv()))
        except (socket.timeout, TimeoutError):
            pass
        finally:
            self.ws.sock.settimeout(30.0)


# ---------------------------------------------------------------------------------------
# a loopback server and a browser
# ---------------------------------------------------------------------------------------
class _Quiet(http.server.SimpleHTTPRequestHandler):
    log: list[tuple[str, int]] = []

    def log_request(self, code="-", size="-"):
        type(self).log.append((self.path, int(code) if str(code).isdigit() else 0))

    def log_message(self, *a):
        pass


@pytest.fixture
def server(tmp_path):
    handler = type("H", (_Quiet,), {"log": []})
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(handler, directory=str(tmp_path)))
    th = threading.Thread(target=httpd.serve_forever, daemon=True)
    th.start()
    try:
        yield f"http://127.0.0.1:{httpd.server_address[1]}", handler.log
    finally:
        httpd.shutdown()
        httpd.server_close()


@pytest.fixture
def browser(tmp_path_factory):
    prof = tmp_path_factory.mktemp("chromium-profile")
    proc = subprocess.Popen([CHROMIUM, *FLAGS, f"--user-data-dir={prof}", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        port_file = prof / "DevToolsActivePort"
        end = time.monotonic() + 60
        while not (port_file.exists() and len(port_file.read_text().split()) >= 2):
            if proc.poll() is not None or time.monotonic() > end:
                pytest.fail(f"chromium did not start (exit {proc.poll()})")
            time.sleep(0.1)
        port, path = port_file.read_text().split()[:2]
        dt = DevTools(f"ws://127.0.0.1:{port}{path}")
        yield dt
        dt.ws.close()
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


CHECK_JS = """(() => {
  const imgs = [...document.images].map(i => ({src: i.currentSrc || i.src, ok: i.complete && i.naturalWidth > 0}));
  const links = [...document.querySelectorAll('a[href]')].map(a => a.href);
  const media = [...document.querySelectorAll('video[src],source[src]')].map(v => v.src);
  const anchors = [...document.querySelectorAll('a[href^="#"]')].map(a => a.getAttribute('href').slice(1))
                   .filter(id => !document.getElementById(id));
  return JSON.stringify({imgs, links, media, anchors, title: document.title});
})()"""


def load_and_check(dt: DevTools, url: str, log: list) -> dict:
    """Open ``url`` in a new tab and return what failed (empty lists when the page is sound)."""
    target = dt.call("Target.createTarget", {"url": "about:blank"})["targetId"]
    sess = dt.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
    for dom in ("Runtime", "Log", "Network", "Page"):
        dt.call(f"{dom}.enable", session=sess)
    dt.events.clear()
    dt.call("Page.navigate", {"url": url}, session=sess)
    dt.wait_for("Page.loadEventFired")
    dt.drain()
    res = json.loads(dt.call("Runtime.evaluate", {"expression": CHECK_JS, "returnByValue": True},
                             session=sess)["result"]["value"])
    mine = [e for e in dt.events if e.get("sessionId") == sess]
    console = [e["params"] for e in mine if e.get("method") == "Runtime.consoleAPICalled"
               and e["params"].get("type") in ("error", "assert", "warning")]
    thrown = [e["params"]["exceptionDetails"].get("text") for e in mine
              if e.get("method") == "Runtime.exceptionThrown"]
    logged = [e["params"]["entry"] for e in mine if e.get("method") == "Log.entryAdded"
              and e["params"]["entry"].get("level") in ("error", "warning")]
    failed = [e["params"] for e in mine if e.get("method") == "Network.loadingFailed"]
    bad_status = [(e["params"]["response"]["url"], e["params"]["response"]["status"]) for e in mine
                  if e.get("method") == "Network.responseReceived" and e["params"]["response"]["status"] >= 400]
    broken_imgs = [i["src"] for i in res["imgs"] if not i["ok"]]
    dead = []
    for link in res["links"] + res["media"]:
        if link.split("#")[0] == url.split("#")[0]:
            continue
        try:
            with urllib.request.urlopen(link.split("#")[0], timeout=30) as r:
                if r.status != 200:
                    dead.append((link, r.status))
        except Exception as e:  # noqa: BLE001 - any failure to fetch is a dead link
            dead.append((link, str(e)))
    dt.call("Target.closeTarget", {"targetId": target})
    return {"console": console, "thrown": thrown, "logged": logged, "failed": failed,
            "bad_status": bad_status, "broken_images": broken_imgs, "dead_links": dead,
            "missing_anchors": res["anchors"], "n_images": len(res["imgs"]),
            "n_links": len(res["links"]), "server_errors": [x for x in log if x[1] >= 400]}


def _assert_sound(got: dict, at_least_images: int) -> None:
    problems = {k: v for k, v in got.items() if isinstance(v, list) and v}
    assert not problems, json.dumps(problems, indent=1, default=str)[:4000]
    assert got["n_images"] >= at_least_images


# ---------------------------------------------------------------------------------------
# the pages
# ---------------------------------------------------------------------------------------
def _scenario(tmp_path: Path, bundle: Path, name: str, aE: float) -> Path:
    p = tmp_path / f"{name}.toml"
    p.write_text(f'name = "{name}"\nbundle = "{bundle}"\n[weights]\nalpha_Uc = 1.0\n'
                 f'alpha_Ub = 0.001\nalpha_E = {aE}\n[run]\niterations = 10\n')
    return p


def test_run_report_pages_load_cleanly_in_chromium(tmp_path, toy_bundles, server, browser, capsys):
    base, log = server
    b = toy_bundles["conference-60"]  # a toy room with camera-view bases
    a = tmp_path / "run_a"
    assert cli.main(["simulate", str(_scenario(tmp_path, b, "lights", 0.0)), "--out", str(a),
                     "--report"]) == 0
    assert "report:" in capsys.readouterr().out
    c = tmp_path / "run_b"
    assert cli.main(["simulate", str(_scenario(tmp_path, b, "energy", 0.1)), "--out", str(c), "-q"]) == 0
    assert cli.main(["report", str(a), str(c), "--out", str(tmp_path / "both")]) == 0
    for page, imgs in (("run_a/report/index.html", 6), ("both/index.html", 12)):
        got = load_and_check(browser, f"{base}/{page}", log)
        _assert_sound(got, imgs)


def test_demo_report_and_video_viewer_load_cleanly_in_chromium(tmp_path, demo_out, server, browser):
    out = demo_out[0]
    shutil.copytree(out / "report", tmp_path / "out" / "report")
    shutil.copytree(out / "runs", tmp_path / "out" / "runs")
    base, log = server
    _assert_sound(load_and_check(browser, f"{base}/out/report/index.html", log), 10)
    _assert_sound(load_and_check(browser, f"{base}/out/runs/video/viewer.html", log), 1)


def test_the_check_catches_a_broken_page(tmp_path, server, browser):
    """The harness fails a page with a missing image, a dead link and a script error."""
    base, log = server
    (tmp_path / "ok.png").write_bytes(base64.b64decode(
        "iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mP8z8BQDwAEhQGAhKmMIQAAAABJRU5ErkJggg=="))
    (tmp_path / "bad.html").write_text(
        "<!doctype html><html><head><link rel='icon' href='data:,'><title>x</title></head><body>"
        "<img src='ok.png'><img src='missing.png'><a href='nowhere.html'>x</a><a href='#gone'>y</a>"
        "<script>console.error('boom'); undefinedFunction();</script></body></html>")
    got = load_and_check(browser, f"{base}/bad.html", log)
    assert [s.rsplit("/", 1)[-1] for s in got["broken_images"]] == ["missing.png"]
    assert [d[0].rsplit("/", 1)[-1] for d in got["dead_links"]] == ["nowhere.html"]
    assert got["missing_anchors"] == ["gone"] and got["console"] and got["thrown"]
    assert any(s == 404 for _, s in got["bad_status"])
    assert ("/missing.png", 404) in got["server_errors"]

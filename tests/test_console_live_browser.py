"""The operator console on a real live run, in headless Chromium (issue 13).

`smms live paper-etc --ui` as the CLI starts it (LiveRun + start_live_console on the
coordinator's session; every node a process, Zenoh full mesh on loopback, real time): the page
shows every slave; dragging the master in the 2D view pulls the master (the master node applies
the `target`) and the slaves' sync error on the page rises; moving the loss slider to 1 makes
the netem drop every packet, which the page counts (lost_forward); a request without the
token gets 403. Screenshots: tmp_path and build/screenshots/console-live.png (`make docs`
copies it into docs/img, which the README shows).

Skips with the reason when /usr/bin/chromium, Playwright or Zenoh is missing."""

from __future__ import annotations

import http.client
import json
import math
import re
import shutil
import threading
import time
from pathlib import Path
from urllib.parse import parse_qs, urlparse

import pytest
from test_console import CHROMIUM, _browser_or_skip  # one skip rule for both

# build/ is ignored by git; `make docs` copies the screenshot into docs/img for the README
DOC_IMG = Path(__file__).resolve().parents[1] / "build" / "screenshots" / "console-live.png"
TIMEOUT = 120.0


def _poll(f, cond, timeout: float, what: str):
    """``f()`` until ``cond(value)`` (bounded); returns the value."""
    deadline = time.monotonic() + timeout
    while True:
        v = f()
        if cond(v):
            return v
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what} (last {v!r})")
        time.sleep(0.05)


def _sync(page) -> list[float]:
    """The page's sync read-out |x_m − (x_si − γ_i)| per slave."""
    return page.evaluate("""() => [...document.querySelectorAll('#sync-now [data-slave]')]
        .map(e => parseFloat(e.dataset.value))""")


def _run_time(page) -> float:
    return page.evaluate("parseFloat(document.getElementById('time').textContent.slice(4))"
                         " || 0")


def _loop_counts(page) -> dict[str, tuple[int, int]]:
    """{node: (misses, steps)} of the counters' per-node deadline-miss row."""
    return {m[1]: (int(m[2]), int(m[3])) for m in re.finditer(
        r"\b(master|slave\d+|gateway) (\d+)/(\d+)", page.inner_text("#counters"))}


def _lost_forward(page) -> int:
    m = re.search(r"lost_forward (-?\d+)", page.inner_text("#counters"))
    return int(m[1]) if m else 0


def _status(url: str, path: str, method: str = "GET") -> int:
    u = urlparse(url)
    c = http.client.HTTPConnection(u.hostname, u.port, timeout=10)
    try:
        c.request(method, path, body=b"{}" if method == "POST" else None,
                  headers={"Content-Type": "application/json"})
        return c.getresponse().status
    finally:
        c.close()


def test_console_drives_a_real_live_run(tmp_path):
    pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed (the 'live' extra)")
    sync_playwright = _browser_or_skip()
    from smms.console.cli import start_live_console
    from smms.live.run import LiveRun

    t_test = time.monotonic()
    # long enough for every stage under CI load (a 15 s run once ended before the loss stage
    # was reached); the test interrupts the run when its checks are done
    live = LiveRun("paper-etc", ["duration=90"], nodes_dir=tmp_path / "nodes", record=False,
                   timeout=TIMEOUT)
    sc = live.sc
    with live:
        live.start()
        srv = start_live_console(live)
        token = parse_qs(urlparse(srv.url).query)["token"][0]
        clock = threading.Thread(target=live.run_clock, daemon=True)
        try:
            assert _status(srv.url, "/") == 403
            assert _status(srv.url, "/api/meta") == 403
            assert _status(srv.url, "/api/command", "POST") == 403
            assert _status(srv.url, "/api/meta?token=" + "x" * len(token)) == 403
            assert _status(srv.url, f"/api/meta?token={token}") == 200
            with sync_playwright() as p:
                b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
                try:
                    _drive(b.new_page(viewport={"width": 1120, "height": 1000}), srv, sc,
                           clock, tmp_path)
                finally:
                    b.close()
        finally:
            srv.stop()
            live.interrupt()  # the checks are done: stop the run early (nodes flush)
            live.wait(TIMEOUT)
        res = live.result()
    nodes = res.summary["live"]["nodes"]
    assert nodes["master"]["operator_targets"]["applied"] >= 1
    assert nodes["master"]["operator_targets"]["rejected"]["forged"] == 0
    assert nodes["netem"]["commands"]["applied"]["network"] >= 1
    assert nodes["netem"]["links_final"]["forward"]["faults"]["loss"] == 1.0
    print(f"browser test wall time {time.monotonic() - t_test:.1f} s")


def _drive(page, srv, sc, clock, tmp_path) -> None:
    page.goto(srv.url, timeout=20000)
    page.wait_for_selector("body[data-ready='1']", state="attached", timeout=20000)
    assert page.inner_text("#mode") == "live"
    clock.start()
    _poll(lambda: _run_time(page), lambda t: t > 1.5, 60.0, "run time 1.5 s on the page")
    for lab in ("m", "s1", "s2", "s3"):  # every slave appears
        assert page.locator(f".agent[data-agent='{lab}'] canvas").count() == 1
    assert page.locator("#sync-now [data-slave]").count() == sc.N
    # the nodes' loops report while the run goes on: steps and deadline misses per node
    loops = _poll(lambda: _loop_counts(page), lambda d: len(d) == sc.N + 2 and all(
        st > 0 for _, st in d.values()), 10.0, "every loop's status on the page")
    assert all(0 <= m <= st for m, st in loops.values()), loops
    per = re.search(r"sent / periodic \(saved\): fwd, bwd\s+(\d+) / (\d+)",
                    page.inner_text("#counters"))
    assert per and 0 < int(per[1]) <= int(per[2]) + 1, page.inner_text("#counters")
    # the team synchronizing before the drag (the virtual systems' error decays from ≈ 1
    # rad): the largest read-out over 0.5 s once it is below 0.05
    _poll(lambda: max(_sync(page)), lambda v: v < 0.05, 40.0, "the team to synchronize")
    before = 0.0
    for _ in range(10):
        before = max(before, *_sync(page))
        time.sleep(0.05)
    # drag the master's tip to q* = q0 + (1.5, −0.5) (its tip where the mouse is released)
    meta = json.loads(page.evaluate("fetch('/api/meta?token=' + new URLSearchParams("
                                    "location.search).get('token')).then(r => r.text())"))
    (l1, l2), q0 = meta["links"][0], meta["q0"]
    q = [q0[0] + 1.5, q0[1] - 0.5]
    tip = (l1 * math.cos(q[0]) + l2 * math.cos(q[0] + q[1]),
           l1 * math.sin(q[0]) + l2 * math.sin(q[0] + q[1]))
    box = page.locator("#view-main").bounding_box()
    k = box["width"] / 520.0  # CSS pixels per canvas pixel
    s = min(520, 400) * 0.46 / meta["reach"]  # app.js project(): canvas pixels per metre
    px, py = box["x"] + k * (260 + s * tip[0]), box["y"] + k * (200 - s * tip[1])
    # K = 30 (D = 3): K = 100 diverged the master (its adaptive law) 0.64 s after such a
    # drag on one CI run; docs/console.md has the measured stiffness limits
    page.fill("#ctl-stiffness", "30")
    page.mouse.move(px - 30 * k, py)
    page.mouse.down()
    page.mouse.move(px, py, steps=5)
    page.mouse.up()
    # without the operator the error keeps decaying (below `before`); pulled away, the master
    # leads the slaves and the error rises (peaks 0.087-0.097 quiet; under CI load the page
    # samples ~1 s apart and saw 0.073 first, after 0.049 before)
    seen: list[tuple[float, float]] = []  # (run time, largest sync error) after the drag

    def sync_after() -> float:
        seen.append((_run_time(page), max(_sync(page))))
        return seen[-1][1]

    try:
        after = _poll(sync_after, lambda v: v > before + 0.015, 20.0,
                      f"the slaves' sync error to react to the drag (before {before:.4g})")
    finally:
        print("after the drag (run time, sync error):",
              [(round(t, 2), round(v, 4)) for t, v in seen[::5]])
    print(f"sync error before the drag {before:.4g}, after {after:.4g} rad")
    page.screenshot(path=str(tmp_path / "console-live-drag.png"), full_page=True)
    # the loss slider to 1: the netem drops every packet, the page counts them
    lost0 = _lost_forward(page)
    page.fill("#ctl-loss", "1")
    _poll(lambda: page.inner_text("#ctl-log"), lambda t: "sent network" in t, 10.0,
          "the page's answer to the loss slider")
    t_loss = _run_time(page)
    assert t_loss < sc.duration - 25.0, f"the run is at t = {t_loss} s: too late to see losses"
    lost = _poll(lambda: _lost_forward(page), lambda v: v >= lost0 + 20, 20.0,
                 f"forward packets counted lost (from {lost0}; run time then {t_loss} s)")
    print(f"lost_forward on the page {lost0} → {lost}")
    page.screenshot(path=str(tmp_path / "console-live.png"), full_page=True)
    DOC_IMG.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(tmp_path / "console-live.png", DOC_IMG)

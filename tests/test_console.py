"""The operator console (smms.console, issue 13): the replay page in a real headless Chromium
(Debian's /usr/bin/chromium driven by Playwright), the token check, the replay feed's ghosts,
and the live feed and operator commands over Zenoh on loopback. Every server listens on
127.0.0.1 and every wait is bounded."""

from __future__ import annotations

import hashlib
import http.client
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from smms.console.commands import CommandError, CommandReceiver, encode_command, validate
from smms.console.feeds import ReplayFeed, ghosts
from smms.console.server import ConsoleServer
from smms.result import Result
from smms.scenario import load_scenario
from smms.simulate import simulate

CHROMIUM = "/usr/bin/chromium"
ROOT = Path(__file__).resolve().parents[1]
# screenshots go to build/ (ignored by git); `make docs` copies them into docs/img for the README
IMG = ROOT / "build" / "screenshots"


def _browser_or_skip():
    if not os.path.exists(CHROMIUM):
        pytest.skip(f"{CHROMIUM} missing (Debian package 'chromium'; make test installs it "
                    f"as root)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed (the 'test' extra)")
    return sync_playwright


@pytest.fixture(scope="module")
def paper_dir(tmp_path_factory):
    res = simulate(load_scenario("paper-etc", {"duration": 2.0}))
    d = tmp_path_factory.mktemp("paper")
    res.save(d, plots=False)
    return d


@pytest.fixture(scope="module")
def ur5_dir(tmp_path_factory):
    res = simulate(load_scenario("ur5-etc", {"duration": 1.0}))
    d = tmp_path_factory.mktemp("ur5")
    res.save(d, plots=False)
    return d


def _get(port: int, path: str, *, host: str | None = None, method: str = "GET",
         body: bytes | None = None) -> tuple[int, bytes]:
    c = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    headers = {"Host": host or f"127.0.0.1:{port}"}
    if body is not None:
        headers["Content-Type"] = "application/json"
    c.request(method, path, body=body, headers=headers)
    r = c.getresponse()
    data = r.read(12) if path.startswith("/api/events") and r.status == 200 else r.read()
    c.close()
    return r.status, data


def _canvas_colors(page, selector: str) -> dict[str, int]:
    """Pixel counts of a canvas by exact colour (hex) — the agents' strokes."""
    return page.evaluate("""(sel) => {
        const c = document.querySelector(sel), d = c.getContext('2d')
            .getImageData(0, 0, c.width, c.height).data, out = {};
        for (let k = 0; k < d.length; k += 4) {
            const h = '#' + [d[k], d[k + 1], d[k + 2]].map(v => v.toString(16).padStart(2, '0'))
                .join('');
            out[h] = (out[h] || 0) + 1;
        }
        return out; }""", selector)


def _canvas_hash(page, selector: str) -> str:
    url = page.evaluate("(s) => document.querySelector(s).toDataURL()", selector)
    return hashlib.sha256(url.encode()).hexdigest()


def _wait_js(page, expr: str, timeout: float = 10.0) -> None:
    """Poll ``expr`` in the page until true (page.wait_for_function evals the predicate
    inside the page, which the console's Content-Security-Policy forbids)."""
    deadline = time.monotonic() + timeout
    while not page.evaluate(expr):
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {expr}")
        time.sleep(0.05)


SLAVE_COLORS = ["#1f77b4", "#d62728", "#2ca02c"]  # app.js PALETTE[0:3]


# ---------------------------------------------------------------------- server, no browser
def test_every_request_without_the_token_gets_403(paper_dir):
    srv = ConsoleServer(ReplayFeed(Result.load(paper_dir)))
    with srv:
        p, tok = srv.port, srv.token
        for path in ("/", "/index.html", "/static/app.js", "/api/meta", "/api/series",
                     "/api/events", "/favicon.ico", "/nope"):
            assert _get(p, path)[0] == 403, path
            assert _get(p, path + "?token=wrong" + tok[:-5])[0] == 403, path
        assert _get(p, "/api/command", method="POST", body=b'{"cmd":"pause"}')[0] == 403
        # the right token from a foreign Host (DNS rebinding) is refused too
        assert _get(p, f"/api/meta?token={tok}", host="evil.example:80")[0] == 403
        st, page = _get(p, f"/?token={tok}")
        assert st == 200 and f"app.js?token={tok}".encode() in page
        st, meta = _get(p, f"/api/meta?token={tok}")
        m = json.loads(meta)
        assert st == 200 and m["labels"] == ["m", "s1", "s2", "s3"] and m["view"] == "2d"
        assert m["commands"] is False
        assert _get(p, f"/api/events?token={tok}")[1].startswith(b"event: hello")
        # a replay has no command sink
        st, _ = _get(p, f"/api/command?token={tok}", method="POST", body=b'{"cmd":"pause"}')
        assert st == 409


def test_replay_ghost_is_the_delayed_hold_of_the_slave_value():
    """protocol all, h = log_dt = dt, constant backward delay D: the master holds x_si(t − D)
    (DESIGN §1), zero before the first arrival (hold_init zero)."""
    D = 0.02
    sc = load_scenario("paper-etc", {"duration": 0.2, "network.protocol": "all",
                                     "network.h": 0.001, "log_dt": 0.001,
                                     "network.backward": {"kind": "constant", "value": D,
                                                          "bound": D}})
    res = simulate(sc)
    g = ghosts(res, [1, 2, 3])
    k = int(round(D / sc.dt))
    for j, i in enumerate([1, 2, 3]):
        np.testing.assert_allclose(g[k:, j], res.x[:-k, i], atol=1e-12)
        np.testing.assert_array_equal(g[:k, j], 0.0)


def test_commands_are_validated_and_authenticated():
    assert validate({"cmd": "network", "loss": 0.2}) == {"cmd": "network", "channel": "both",
                                                        "loss": 0.2}
    for bad, word in (({"cmd": "fly"}, "fly"), ({"cmd": "network"}, "delay_bound"),
                      ({"cmd": "network", "loss": 1.5}, "loss"),
                      ({"cmd": "target", "q": [0.1]}, "target.q"),
                      ({"cmd": "trigger", "sigma": 0}, "sigma"),
                      ({"cmd": "slave", "slave": 4, "action": "kill"}, "slave.slave"),
                      ({"cmd": "pause", "paused": "yes"}, "paused"),
                      ({"cmd": "protocol", "protocol": "random"}, "tod or rr"),
                      ({"cmd": "record", "recording": True, "x": 1}, "unknown field")):
        with pytest.raises(CommandError, match=re.escape(word)):
            validate(bad, n=2, N=3)
    key = os.urandom(32)
    rx = CommandReceiver(key, n=2, N=3)
    body = {"v": 1, "cmd": "pause", "paused": True, "seq": 5, "t": time.time()}
    pkt = encode_command(body, key)
    assert rx.accept(pkt)["paused"] is True
    assert rx.accept(pkt) == "replayed"
    assert rx.accept(encode_command({**body, "seq": 6}, os.urandom(32))) == "forged"
    assert rx.accept(pkt[:10]) == "truncated"
    assert rx.accept(encode_command({**body, "seq": 7, "paused": 1}, key)) == "invalid"
    assert rx.accept(encode_command({**body, "seq": 8, "v": 2}, key)) == "malformed"
    assert rx.rejected == {"truncated": 1, "forged": 1, "malformed": 1, "misrouted": 0,
                           "invalid": 1, "replayed": 1, "stale": 0}


def test_view_cli_refuses_a_directory_that_is_not_a_result(tmp_path):
    p = subprocess.run([sys.executable, "-m", "smms.console", str(tmp_path)],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "no summary.json" in p.stderr


def test_view_and_ui_arguments_register_on_a_parser():
    import argparse

    from smms.console.cli import add_console_commands, add_ui_arguments, cmd_view

    p = argparse.ArgumentParser(prog="smms")
    add_console_commands(p.add_subparsers(dest="command"))
    a = p.parse_args(["view", "out/x", "--port", "8123"])
    assert (a.result, a.port, a.func) == ("out/x", 8123, cmd_view)
    with pytest.raises(SystemExit):
        p.parse_args(["view", "out/x", "--port", "70000"])
    live = argparse.ArgumentParser()
    add_ui_arguments(live)
    assert vars(live.parse_args(["--ui", "--ui-port", "0"])) == {"ui": True, "ui_port": 0}


def test_replay_series_is_strided_for_long_logs(paper_dir):
    from smms.console.feeds import frame_rows

    for L in (1, 7, 2500, 2501, 10_000):
        r = frame_rows(L)
        assert r[0] == 0 and r[-1] == L - 1 and r.size <= 2500 and np.all(np.diff(r) > 0)
    feed = ReplayFeed(Result.load(paper_dir))
    s = feed.series()
    L = len(feed.res.t)  # 201 rows: sent whole
    assert len(s["t"]) == len(s["pose"]["q"]) == len(s["sync_max"]) == L
    assert len(s["counts"]["forward"]) == len(s["sync"][0]) == L and s["stride"] == 1
    assert s["counts"]["forward"][-1] == feed.res.summary["transmissions"]["forward"]
    assert s["counts"]["periodic"][-1] == feed.res.summary["periodic_transmissions"]


# ---------------------------------------------------------------------- browser: replay
def _start_view(result_dir: Path) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([sys.executable, "-m", "smms.console", str(result_dir)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if line.startswith("http://127.0.0.1:"):
            return proc, line.strip()
        if not line and proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError(f"smms view printed no URL: {proc.stderr.read()}")


def test_replay_page_in_chromium_planar2(paper_dir):
    sync_playwright = _browser_or_skip()
    proc, url = _start_view(paper_dir)
    try:
        assert re.fullmatch(r"http://127\.0\.0\.1:\d+/\?token=[A-Za-z0-9_\-]{40,}", url)
        with sync_playwright() as p:
            b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
            try:
                page = b.new_page(viewport={"width": 1120, "height": 860})
                errors: list[str] = []
                page.on("pageerror", lambda e: errors.append(str(e)))
                page.on("console", lambda m: m.type == "error" and errors.append(m.text))
                page.goto(url, timeout=20000)
                page.wait_for_selector("body[data-ready='1']", state="attached", timeout=20000)
                # every agent has its figure and its legend entry, every slave its colour
                for lab in ("m", "s1", "s2", "s3"):
                    assert page.locator(f".agent[data-agent='{lab}'] canvas").count() == 1
                    assert page.locator(f".legend-item[data-agent='{lab}']").count() == 1
                cols = _canvas_colors(page, "#view-main")
                for c in SLAVE_COLORS + ["#111111"]:
                    assert cols.get(c, 0) > 30, (c, sorted(cols.items(), key=lambda x: -x[1])[:8])
                assert page.inner_text("#time").startswith("t = 0.000 s")
                s0 = float(page.get_attribute("#sync-max-now", "data-value"))
                plot0 = _canvas_hash(page, "#plot-sync")
                view0 = _canvas_hash(page, "#view-main")
                # scrub to the middle: time, the sync read-out, the plot and the view change
                page.fill("#scrub", "500")
                assert page.inner_text("#time").startswith("t = 1.000 s")
                s1 = float(page.get_attribute("#sync-max-now", "data-value"))
                assert s1 != s0
                assert _canvas_hash(page, "#plot-sync") != plot0
                assert _canvas_hash(page, "#view-main") != view0
                assert "0 (offline" in page.inner_text("#counters")
                # play at 4×: time advances and stops at the end
                page.fill("#scrub", "0")
                page.select_option("#speed", "4")
                page.click("#play")
                _wait_js(page, "document.getElementById('play').dataset.state === 'paused'",
                         15.0)
                assert page.inner_text("#time").startswith("t = 2.000 s")
                # the sync plot after the run: error fell (what the page plots is the log)
                assert float(page.get_attribute("#sync-max-now", "data-value")) < s0
                page.fill("#scrub", "400")
                IMG.mkdir(parents=True, exist_ok=True)
                shot = IMG / "console-replay.png"
                page.screenshot(path=str(shot), full_page=True)
                assert shot.stat().st_size < 300_000
                assert errors == []
            finally:
                b.close()
    finally:
        proc.terminate()
        proc.wait(10)


def test_replay_page_in_chromium_ur5_3d(ur5_dir, tmp_path):
    from smms.console.cli import load_replay

    sync_playwright = _browser_or_skip()
    with ConsoleServer(load_replay(ur5_dir)) as srv, sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            page = b.new_page(viewport={"width": 1120, "height": 860})
            page.goto(srv.url, timeout=20000)
            page.wait_for_selector("body[data-ready='1']", state="attached", timeout=20000)
            assert "ur5 (3d)" in page.inner_text("#run-info")
            for lab in ("m", "s1", "s2"):
                assert page.locator(f".agent[data-agent='{lab}'] canvas").count() == 1
            cols = _canvas_colors(page, "#view-main")
            for c in SLAVE_COLORS[:2] + ["#111111"]:
                assert cols.get(c, 0) > 30, c
            # orbit: dragging the 3D view changes the projection
            before = _canvas_hash(page, "#view-main")
            box = page.locator("#view-main").bounding_box()
            page.mouse.move(box["x"] + 200, box["y"] + 200)
            page.mouse.down()
            page.mouse.move(box["x"] + 300, box["y"] + 230, steps=5)
            page.mouse.up()
            assert _canvas_hash(page, "#view-main") != before
            page.fill("#scrub", "700")
            assert page.inner_text("#time").startswith("t = 0.700 s")
            page.screenshot(path=str(tmp_path / "console-replay-3d.png"), full_page=True)
        finally:
            b.close()


# ---------------------------------------------------------------------- live feed + commands
def test_live_feed_and_commands_over_zenoh_in_chromium(tmp_path):
    """A fake run over Zenoh loopback (a test session publishes MASTER, SLAVE and PICK
    messages as the nodes would): the page shows every slave and the time advancing; the
    drag, the sliders and the buttons publish authenticated commands that a subscriber
    receives. The real nodes do not consume these commands yet (docs/console.md)."""
    pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed (the 'live' extra)")
    sync_playwright = _browser_or_skip()
    from smms.console.commands import Commands, command_key
    from smms.console.live import LiveFeed
    from smms.live.messages import Kind, Sender, generate_key
    from smms.live.transport import Keys, Transport, TransportConfig, free_port, loopback

    sc = load_scenario("paper-etc")
    run, key = "tconsole", generate_key()
    keys = Keys(run)
    port = free_port()
    got: list[dict] = []
    with Transport(TransportConfig(listen=(loopback(port),))) as tr_console, \
            Transport(TransportConfig(listen=(), connect=(loopback(port),),
                                      data_qos="reliable")) as tr_nodes:  # exact counts
        feed = LiveFeed(sc, run, key, tr_console)
        reach = feed.meta()["reach"]
        assert reach == pytest.approx(0.32 + 2 * 0.13)  # the longest arm, slave 2
        cmds = Commands(tr_console, run, key, n=sc.n, N=sc.N)
        rx = CommandReceiver(key, n=sc.n, N=sc.N, max_age=30.0)
        tr_nodes.subscribe_raw(command_key(run), lambda b: got.append(rx.accept(b)))
        master = Sender(key, 0)
        pm = tr_nodes.raw_publisher(keys.master_x)
        pmn = tr_nodes.raw_publisher(keys.master_x_net)
        ps = {i: tr_nodes.raw_publisher(keys.slave_x(i)) for i in (1, 2, 3)}
        ss = {i: Sender(key, i) for i in (1, 2, 3)}
        gw = Sender(key, 0xFFFF0000)
        pg = tr_nodes.raw_publisher(keys.gw_pick)
        pgn = tr_nodes.raw_publisher(keys.gw_pick_net)
        assert pm.wait_matching(10.0) and pgn.wait_matching(10.0)

        released = []  # (master, pick) packets the "link" releases after their sources

        def publish(step: int) -> None:
            t = step * 0.01
            xm = np.array([0.6 + t, -0.4])
            data, fdata = (master.encode(Kind.MASTER, xm, t_send=t, step=step, channel=c)[1]
                           for c in (keys.master_x, keys.master_x_net))
            pm.put(data)
            for i in (1, 2, 3):
                xs = xm + sc.offsets[i] + 0.1 * i * np.exp(-t)
                ps[i].put(ss[i].encode(Kind.SLAVE, xs, t_send=t, step=step, slave=i - 1,
                                       channel=keys.slave_x(i))[1])
            i = 1 + step % 3
            pick, fpick = (gw.encode(Kind.PICK, xm + sc.offsets[i], t_send=t, step=step,
                                     slave=i - 1, instant=step, channel=c)[1]
                           for c in (keys.gw_pick, keys.gw_pick_net))
            pg.put(pick)
            released.append((fdata, fpick))  # (a direct link without netem signs net/ itself)

        for step in range(5):
            publish(step)
        # as a real link does, the net/ copies arrive after their sources (latency ≥ 0)
        deadline = time.monotonic() + 10
        while feed.snapshot()["counts"]["backward_sent"] < 5 and time.monotonic() < deadline:
            time.sleep(0.02)
        for data, pick in released:
            pmn.put(data)
            pgn.put(pick)
        deadline = time.monotonic() + 10
        while feed.snapshot()["counts"]["backward_delivered"] < 5 and time.monotonic() < deadline:
            time.sleep(0.02)
        snap = feed.snapshot()
        assert snap["counts"] == {"forward_sent": 5, "forward_delivered": 5, "backward_sent": 5,
                                  "backward_delivered": 5, "reports": 15}
        assert snap["picks"] == [2, 2, 1]
        assert snap["t"] == pytest.approx(0.04)
        # sync of the virtual systems: |x_m − (x_si − γ_i)| = 0.1·i·√2·e^{−t}
        np.testing.assert_allclose(snap["sync"], [0.1 * i * np.sqrt(2) * np.exp(-0.04)
                                                  for i in (1, 2, 3)], rtol=1e-5)
        assert snap["latency"]["forward"] is not None

        with ConsoleServer(feed, cmds, period=0.05) as srv, sync_playwright() as p:
            b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
            try:
                page = b.new_page(viewport={"width": 1120, "height": 1000})
                page.goto(srv.url, timeout=20000)
                page.wait_for_selector("body[data-ready='1']", state="attached", timeout=20000)
                assert page.inner_text("#mode") == "live"
                _wait_js(page, "document.getElementById('time').textContent.includes('0.040')")
                for lab in ("m", "s1", "s2", "s3"):
                    assert page.locator(f".agent[data-agent='{lab}'] canvas").count() == 1
                for step in range(5, 40):
                    publish(step)
                _wait_js(page, "document.getElementById('time').textContent.includes('0.390')")
                cols = _canvas_colors(page, "#view-main")
                for c in SLAVE_COLORS:
                    assert cols.get(c, 0) > 30, c
                assert page.locator("#sync-now [data-slave='3']").count() == 1
                # drag the master: the target's tip follows the mouse (2-link IK on the page)
                box = page.locator("#view-main").bounding_box()
                page.mouse.move(box["x"] + 260 + 80, box["y"] + 200 - 60)
                page.mouse.down()
                page.mouse.move(box["x"] + 260 + 100, box["y"] + 200 - 90, steps=4)
                page.mouse.up()
                page.fill("#ctl-loss", "0.2")
                page.fill("#ctl-sigma", "1.5")
                page.select_option("#ctl-protocol", "rr")
                page.click("button[data-slave='2'][data-action='kill']")
                page.click("#ctl-pause")
                page.click("#ctl-record")
                page.screenshot(path=str(tmp_path / "console-live.png"), full_page=True)
                print("live screenshot:", tmp_path / "console-live.png")
                deadline = time.monotonic() + 10
                while time.monotonic() < deadline and not any(
                        isinstance(g, dict) and g["cmd"] == "record" for g in got):
                    time.sleep(0.05)
            finally:
                b.close()
        feed.close()
    bad = [g for g in got if not isinstance(g, dict)]
    assert bad == [], (bad, rx.last_error)
    by = {}
    for g in got:
        by.setdefault(g["cmd"], []).append(g)
    assert by["network"][0]["loss"] == pytest.approx(0.2)
    assert by["trigger"][0]["sigma"] == pytest.approx(1.5)
    assert by["protocol"][0]["protocol"] == "rr"
    assert by["slave"][0] == {**by["slave"][0], "slave": 2, "action": "kill"}
    assert by["pause"][0]["paused"] is True and by["record"][0]["recording"] is True
    # the last target: its planar2 tip (l1, l2 = 2·lc2) is where the mouse was released
    q = np.array(by["target"][-1]["q"])
    assert by["target"][-1]["active"] is True and len(by["target"]) >= 2
    l1, l2 = 0.3, 2 * 0.12  # the master's l1 and 2·lc2 (paper-etc preset)
    tip = np.array([l1 * np.cos(q[0]) + l2 * np.cos(q[0] + q[1]),
                    l1 * np.sin(q[0]) + l2 * np.sin(q[0] + q[1])])
    s = min(520, 400) * 0.46 / reach  # app.js project(): pixels per metre in the 2D view
    np.testing.assert_allclose(tip, [100 / s, 90 / s], atol=2 / s)
    assert [c["seq"] for c in got] == sorted(c["seq"] for c in got)
    assert cmds.sent[-1]["cmd"] == "record"


def test_real_live_run_watched_in_chromium(tmp_path):
    """`smms live paper-etc` in real time (every node a process, Zenoh full mesh on loopback)
    watched through start_live_console on the coordinator's session: the page's time
    advances, the counters grow and the sync error of the virtual systems falls. (Watching
    only; the commands on a real run: tests/test_console_live_browser.py.)"""
    pytest.importorskip("zenoh", reason="eclipse-zenoh is not installed (the 'live' extra)")
    sync_playwright = _browser_or_skip()
    import threading

    from smms.console.cli import start_live_console
    from smms.live.run import LiveRun

    with LiveRun("paper-etc", ["duration=2.5"], nodes_dir=tmp_path / "nodes", record=False,
                 timeout=60.0) as live:
        live.start()
        srv = start_live_console(live)
        clock = threading.Thread(target=live.run_clock, daemon=True)
        try:
            with sync_playwright() as p:
                b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
                try:
                    page = b.new_page(viewport={"width": 1120, "height": 1000})
                    page.goto(srv.url, timeout=20000)
                    page.wait_for_selector("body[data-ready='1']", state="attached",
                                           timeout=20000)
                    clock.start()
                    t_of = "parseFloat(document.getElementById('time').textContent.slice(4))"
                    _wait_js(page, f"{t_of} > 0.3", 60.0)
                    s_early = float(page.get_attribute("#sync-now [data-slave='1']",
                                                       "data-value"))
                    _wait_js(page, f"{t_of} > 1.8", 30.0)
                    s_late = float(page.get_attribute("#sync-now [data-slave='1']",
                                                      "data-value"))
                    assert s_late < s_early
                    counters = page.inner_text("#counters")
                    sent = int(re.search(r"forward sent / delivered\s+(\d+)", counters)[1])
                    assert sent > 20
                    for lab in ("m", "s1", "s2", "s3"):
                        assert page.locator(f".agent[data-agent='{lab}'] canvas").count() == 1
                finally:
                    b.close()
        finally:
            srv.stop()
            clock.join(30)
        live.wait(30)

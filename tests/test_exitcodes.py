"""smms.exitcodes: a Ctrl-C while a command starts is never lost, even when Python can only
report its KeyboardInterrupt as unraisable (raised inside a ctypes callback, as llvmlite's
object-cache notification is while Numba compiles)."""

from __future__ import annotations

import subprocess
import sys

import pytest

_CALLBACK = """
import ctypes, os, signal, sys, time
from smms.exitcodes import STARTUP_SIGINT, watch_startup_interrupts
if sys.argv[1] == "watch":
    watch_startup_interrupts()

def callback():
    os.kill(os.getpid(), signal.SIGINT)
    time.sleep(0.2)  # the handler runs here, inside the callback

ctypes.CFUNCTYPE(None)(callback)()
print("ran on", STARTUP_SIGINT.is_set())
"""


@pytest.mark.parametrize("mode", ["watch", "python"])
def test_an_interrupt_inside_a_ctypes_callback_is_remembered(mode):
    r = subprocess.run([sys.executable, "-c", _CALLBACK, mode], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    if mode == "python":  # what happened before: printed, lost, and the process ran on
        assert r.stdout.strip() == "ran on False" and "Exception ignored" in r.stderr
    else:  # kept: the command sees it when it takes SIGINT over; nothing printed
        assert r.stdout.strip() == "ran on True" and r.stderr == "", r.stderr


def test_other_unraisable_exceptions_are_still_reported():
    code = ("import ctypes; from smms.exitcodes import watch_startup_interrupts; "
            "watch_startup_interrupts(); "
            "ctypes.CFUNCTYPE(None)(lambda: 1 / 0)(); print('after')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == "after" and "ZeroDivisionError" in r.stderr


def test_a_remembered_interrupt_stops_smms_node_and_smms_live_as_they_take_sigint_over(
        tmp_path):
    """The commands that take SIGINT over check the mark: `smms node` stops with its report
    ("interrupted", 130) instead of waiting for its run, and `smms live` ends "interrupted
    while starting" (130) before it starts a node."""
    pytest.importorskip("zenoh", reason="the 'live' extra")
    from smms.live.messages import generate_key, write_key
    from smms.live.transport import free_port

    kf = write_key(tmp_path / "k.hex", generate_key())
    node = ["node", "master", "paper-etc", "--run", "alone", "--key-file", str(kf), "--out",
            str(tmp_path / "node"), "--timeout", "60", "--listen",
            f"tcp/127.0.0.1:{free_port()}"]
    live = ["live", "paper-etc", "--lockstep", "--duration", "0.05", "--out",
            str(tmp_path / "live")]
    code = ("import sys; from smms.exitcodes import STARTUP_SIGINT; STARTUP_SIGINT.set(); "
            "from smms.live.cli import guarded_main; sys.exit(guarded_main(sys.argv[1:]))")
    for argv in (node, live):
        r = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                           timeout=60)
        assert r.returncode == 130 and "Traceback" not in r.stderr, (argv[0], r.stderr[-2000:])
    assert "interrupted while starting" in r.stderr
    assert not (tmp_path / "live").exists() or not any((tmp_path / "live").iterdir())

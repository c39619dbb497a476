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

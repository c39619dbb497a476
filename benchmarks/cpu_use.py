"""CPU time a command costs on this machine, its forked children included.

``time`` counts only the processes a command waits for; the nodes of ``smms live`` are forked
from multiprocessing's fork server and their CPU time is lost to it. This reads the machine's
busy time from ``/proc/stat`` before and after the command (so run it on an otherwise idle
machine), and with ``--per-process`` samples every new process's user + system time from
``/proc/PID/stat`` every 30 ms (a process's last ≤ 30 ms are missed), printing one line per
process (its name as ``ps -o comm`` shows it: ``smms-slave1`` for a forked node).

Usage::

    python benchmarks/cpu_use.py [--per-process] -- COMMAND [ARGS ...]
    python benchmarks/cpu_use.py --per-process -- \\
        python -m smms.live live paper-etc --duration 0.5 --no-plots --json --out /tmp/cpu-run

Linux only.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

TICK = os.sysconf("SC_CLK_TCK")


def machine_busy_s() -> float:
    """Seconds of CPU time the machine spent busy (not idle, not waiting for I/O) since boot."""
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    return (sum(v) - v[3] - v[4]) / TICK


def processes() -> dict[int, tuple[str, float]]:
    """pid → (name, user + system CPU seconds) of every process now."""
    out = {}
    for p in os.listdir("/proc"):
        if not p.isdigit():
            continue
        try:
            with open(f"/proc/{p}/stat") as f:
                st = f.read()
        except OSError:
            continue
        name = st[st.index("(") + 1:st.rindex(")")]
        fields = st[st.rindex(")") + 2:].split()
        out[int(p)] = (name, (int(fields[11]) + int(fields[12])) / TICK)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--per-process", action="store_true",
                    help="also sample each new process's CPU time every 30 ms")
    ap.add_argument("command", nargs=argparse.REMAINDER, help="-- COMMAND [ARGS ...]")
    args = ap.parse_args(argv)
    cmd = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not cmd:
        ap.error("a command to run, after --")
    before = set(processes()) if args.per_process else set()
    busy0, t0 = machine_busy_s(), time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
    seen: dict[int, tuple[str, float]] = {}
    while proc.poll() is None:
        if args.per_process:
            for pid, (name, cpu) in processes().items():
                if pid not in before:
                    seen[pid] = (seen.get(pid, (name,))[0] if name == "python" else name, cpu)
        time.sleep(0.03)
    wall, busy = time.monotonic() - t0, machine_busy_s() - busy0
    for pid, (name, cpu) in sorted(seen.items()):
        if cpu >= 0.01:
            print(f"{pid:8d} {name:16s} {cpu:6.2f} CPU-s")
    if seen:
        print(f"sampled processes: {sum(c for _, c in seen.values()):.2f} CPU-s")
    load = open("/proc/loadavg").read().split()[0]
    print(f"exit {proc.returncode}; wall {wall:.2f} s; machine busy {busy:.2f} CPU-s; "
          f"load average {load}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

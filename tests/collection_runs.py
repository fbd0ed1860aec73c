"""A collection run killed mid-way, for the kill-and-resume tests of trees/collect_align.py and collect_insert.py."""
import os
import signal
import subprocess
import time
from pathlib import Path

from recordings.dataset import committed_count

REPO = Path(__file__).resolve().parents[1]
#: The environment of the collection processes: output unbuffered, so a kill loses none of it.
ENV = dict(os.environ, PYTHONUNBUFFERED="1")


def kill_when_committed(cmd: list, out: Path, n: int, *, timeout_s: float, poll_s: float, then_s: float = 0.0) -> int:
    """Run the collection ``cmd`` (from the repository), SIGKILL it ``then_s`` after its store ``out`` holds ``n``
    committed samples (it must still be running then); the committed count after the kill."""
    return signal_when_committed(cmd, out, n, signal.SIGKILL, timeout_s=timeout_s, poll_s=poll_s, then_s=then_s)[0]


def signal_when_committed(cmd: list, out: Path, n: int, sig, *, timeout_s: float, poll_s: float,
                          then_s: float = 0.0) -> tuple:
    """Run the collection ``cmd`` (from the repository), send it ``sig`` ``then_s`` after its store ``out`` holds
    ``n`` committed samples (it must still be running then), wait for it; (committed count after it ended, its
    exit status, its output, seconds from the signal to its end)."""
    proc = subprocess.Popen(cmd, cwd=REPO, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + timeout_s
        while committed_count(out) < n and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(poll_s)
        assert proc.poll() is None, proc.stdout.read().decode()[-2000:]
        time.sleep(then_s)
        t0 = time.monotonic()
        proc.send_signal(sig)
        rc = proc.wait(60)
        stop_s = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    return committed_count(out), rc, proc.stdout.read().decode(), stop_s


def resume(cmd: list, timeout_s: float) -> subprocess.CompletedProcess:
    """Run ``cmd --resume`` to its end (the output captured as text)."""
    return subprocess.run(cmd + ["--resume"], cwd=REPO, env=ENV, capture_output=True, text=True, timeout=timeout_s)

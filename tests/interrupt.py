"""Stopping a facepuppet command part way, as a user does: wait for its first progress line, then a signal."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path


def interrupt(folder: Path, signum: int, *args: str, timeout: float = 240.0) -> tuple[int, str, str]:
    """Start ``facepuppet *args`` with no display (stdout and stderr to files in ``folder``, as a log would be),
    wait for its first progress line (frames are being written), send ``signum``; (exit status, stdout, stderr)."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    out_path, err_path = Path(folder) / "stdout.txt", Path(folder) / "stderr.txt"
    with open(out_path, "w") as out, open(err_path, "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "puppet.cli", *args], stdout=out, stderr=err, env=env)
        try:
            deadline = time.monotonic() + timeout
            while " left" not in err_path.read_text():
                assert proc.poll() is None, f"ended early ({proc.returncode}): {err_path.read_text()}"
                assert time.monotonic() < deadline, f"no progress line in {timeout:g} s"
                time.sleep(0.2)
            proc.send_signal(signum)
            code = proc.wait(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return code, out_path.read_text(), err_path.read_text()

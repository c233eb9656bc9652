"""A sweep's worker processes end when the sweep process is killed (no orphans left busy)."""

import subprocess
import sys
import time
from pathlib import Path

CHILD = """
import os, sys, time
from concurrent.futures import ProcessPoolExecutor
import multiprocessing as mp
from assistron.experiments.sweep import exit_with_parent

if __name__ == "__main__":
    pool = ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"),
                               initializer=exit_with_parent, initargs=(os.getpid(),))
    print(pool.submit(os.getpid).result(), flush=True)
    pool.submit(time.sleep, 120)
    time.sleep(0.5)
    os._exit(0)  # like SIGKILL: no pool shutdown, the worker is mid-task
"""


def _alive(pid: int) -> bool:
    status = Path(f"/proc/{pid}/status")
    try:
        return "State:\tZ" not in status.read_text()
    except FileNotFoundError:
        return False


def test_a_worker_ends_when_its_sweep_process_dies(tmp_path):
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    out = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=120, check=True
    )
    worker = int(out.stdout.split()[0])
    deadline = time.monotonic() + 15
    while _alive(worker) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _alive(worker), "the worker outlived the sweep that started it"

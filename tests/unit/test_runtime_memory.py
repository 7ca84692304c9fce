"""The services' periodic ``malloc_trim(0)`` (common.runtime): freed arena pages go back.

A flood of goals made the navigator's resident memory rise by about 20 MB a flood under load,
with nothing kept (docs/reliability.md, "Floods and soak"): glibc keeps what threads freed in
their arenas. This checks the mechanism itself on this process."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest

from common import runtime


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise AssertionError("no VmRSS")


def test_malloc_trim_hands_back_what_threads_freed():
    trim = runtime.malloc_trim()
    if trim is None:
        pytest.skip("the C library has no malloc_trim (not glibc)")
    keep = []

    def churn() -> None:
        # 15 MB a thread in small blocks (arena memory, not mmap), freed but one block in 50
        # kept: the kept ones pin the arena's top, so glibc does not shrink it on its own
        blocks = [bytearray(1500) for _ in range(10000)]
        keep.extend(blocks[::50])
        del blocks

    threads = [threading.Thread(target=churn) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    freed = rss_mb()
    trim()
    after = rss_mb()
    print(f"freed {freed:.1f} MB -> trimmed {after:.1f} MB")
    assert freed - after > 10.0, (freed, after)  # 26-55 MB measured; 0 without the trim
    assert len(keep) == 4 * 200  # what is live stays

"""`silent`: a process that starts but never declares its liveliness token (a hung service),
for the launcher's "did not come up" test. It exits on SIGTERM."""

import signal
import sys
import time

signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
while True:
    time.sleep(0.1)

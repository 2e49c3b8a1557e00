"""Child process of test_sequence_sigkill: runs §5 on the swinging sample, printing where it is
(``frame <t>:`` per grown frame, ``write <t>`` per stored frame, slowed so the parent can
SIGKILL it there)."""

import sys
import time

from test_sequence import PARAMS, _inputs

from dynhair.export.store import DynamicStrandsWriter
from dynhair.spacetime.sequence import reconstruct_sequence


def main(work, store, delay):
    real = DynamicStrandsWriter.write_frame

    def slow_write(self, t, *a, **k):
        print(f"write {t}", flush=True)
        time.sleep(delay)
        return real(self, t, *a, **k)

    DynamicStrandsWriter.write_frame = slow_write
    _, inp = _inputs()

    def say(msg):
        print(msg, flush=True)
        if msg.startswith("frame "):
            time.sleep(delay)

    reconstruct_sequence(inp, work, store, None, PARAMS, log=say)
    print("done", flush=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], float(sys.argv[3]))

"""A small misbehaving child for supervisor tests: ignores signals, stops itself, or crashes.

    misbehave.py [--ignore INT,TERM] [--stop-self] [--exit-code N] [--marker FILE] [agent flags]

Writes FILE (if given) once its signal handlers are set, then, by mode: exits with N at
once, SIGSTOPs itself (then writes FILE.resumed and exits 0), or sleeps (at most 120 s, so
it can never outlive a broken test for long). Unknown flags (an agent's) are ignored.
"""

import argparse
import os
import signal
import sys
import time

p = argparse.ArgumentParser(allow_abbrev=False)
p.add_argument("--ignore", default="")
p.add_argument("--stop-self", action="store_true")
p.add_argument("--exit-code", type=int)
p.add_argument("--marker")
args, _ = p.parse_known_args()

for name in filter(None, args.ignore.split(",")):
    signal.signal(getattr(signal, "SIG" + name), signal.SIG_IGN)
if "INT" not in args.ignore:
    signal.signal(signal.SIGINT, lambda *_: sys.exit(0))
if args.marker:
    with open(args.marker, "w") as fh:
        fh.write(str(os.getpid()))
if args.exit_code is not None:
    sys.exit(args.exit_code)
if args.stop_self:
    os.kill(os.getpid(), signal.SIGSTOP)
    if args.marker:
        with open(args.marker + ".resumed", "w") as fh:
            fh.write("resumed")
    sys.exit(0)
deadline = time.monotonic() + 120
while time.monotonic() < deadline:
    time.sleep(0.05)  # deliberate: a child that hangs until killed (bounded by the deadline)

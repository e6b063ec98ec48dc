"""Progress of the benchmark driver's stages (tools/benchmark.py, tools/protocol_study.py).

A stage runs one pdcast command with its output appended to a log. pdcast writes a plain progress
line there each time another 10 % of its work is done (`train: step 25/250 (10%) loss ...`,
src/progress.rs); `run_logged` follows the log while the command runs and shows those lines: on a
terminal as one line redrawn in place, otherwise each printed as it comes, prefixed with the stage
(`benchmark: train pdcast: step 25/250 (10%) ...`), so that `make benchmark`'s log gets about ten
lines a stage.
"""
import re
import shutil
import subprocess
import sys

PROGRESS = re.compile(r"^(train|eval|stream|gen-data): (\w+ \d+/\d+ \(\d+%\).*)$")


class Relay:
    """Shows the progress lines that a log gains after `start` (a byte offset)."""

    def __init__(self, prefix, log, start, tty):
        self.prefix, self.log, self.offset, self.tty = prefix, log, start, tty
        self.partial = b""
        self.drawn = False

    def poll(self):
        with open(self.log, "rb") as f:
            f.seek(self.offset)
            data = f.read()
        self.offset += len(data)
        *lines, self.partial = (self.partial + data).split(b"\n")
        for raw in lines:
            m = PROGRESS.match(raw.decode("utf-8", "replace").rstrip("\r"))
            if m:
                self.show(f"{self.prefix}: {m.group(2)}")

    def show(self, text):
        if self.tty:
            width = shutil.get_terminal_size((100, 20)).columns - 1
            sys.stdout.write("\r\x1b[K" + text[:width])
            self.drawn = True
        else:
            sys.stdout.write(text + "\n")
        sys.stdout.flush()

    def close(self):
        if self.drawn:
            sys.stdout.write("\n")
            sys.stdout.flush()


def run_logged(cmd, log, cwd, prefix, tty=None):
    """Runs `cmd` in `cwd` with stdout and stderr appended to `log`, showing its progress lines
    prefixed with `prefix` (redrawn in place when stdout is a terminal); returns the exit code."""
    tty = sys.stdout.isatty() if tty is None else tty
    with open(log, "ab") as out:
        relay = Relay(prefix, log, out.tell(), tty)
        p = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, cwd=cwd)
        while True:
            try:
                code = p.wait(timeout=0.5 if tty else 2.0)
                break
            except subprocess.TimeoutExpired:
                relay.poll()
            except BaseException:  # Ctrl-C: the child got it too; wait for it, then go on
                p.wait()
                relay.close()
                raise
    relay.poll()
    relay.close()
    return code

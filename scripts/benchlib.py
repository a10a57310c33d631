"""Shared helpers of the benchmark scripts: tables printed as Markdown and kept."""
from __future__ import annotations

import platform


class Report:
    """Collects printed lines (Markdown) and raw results."""

    def __init__(self):
        self.lines: list[str] = []
        self.data: dict = {}

    def say(self, text: str = "") -> None:
        print(text, flush=True)
        self.lines.append(text)

    def block(self, text: str) -> None:
        self.say("```")
        for line in str(text).splitlines():
            self.say(line)
        self.say("```")
        self.say()

    def table(self, header: list[str], rows: list[list]) -> None:
        cells = [[str(c) for c in r] for r in rows]
        widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h)
                  for i, h in enumerate(header)]
        fmt = lambda r: "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |"  # noqa: E731
        self.say(fmt(header))
        self.say("|" + "|".join("-" * (w + 2) for w in widths) + "|")
        for r in cells:
            self.say(fmt(r))
        self.say()


def cpu_name() -> str:
    """The CPU's model name (from /proc/cpuinfo where there is one)."""
    cpu = platform.processor() or "?"
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return cpu


def load_average() -> float:
    """The 1-minute load average (what every table reports beside its timings)."""
    import os

    return os.getloadavg()[0]


def replace_section(path, heading: str, text: str) -> None:
    """Replace the Markdown section that starts with the line ``heading``
    (``## Title``) up to the next heading of the same level in ``path``, or
    append it; the rest of the file stays as it is."""
    import re
    from pathlib import Path

    path = Path(path)
    level = heading.split(" ", 1)[0]
    body = heading + "\n\n" + text.strip() + "\n"
    old = path.read_text() if path.exists() else "# Benchmarks\n"
    m = re.search(rf"^{re.escape(heading)}[ \t]*\n", old, flags=re.M)
    if m is None:
        new = old.rstrip("\n") + "\n\n" + body
    else:
        nxt = re.search(rf"^{level} ", old[m.end():], flags=re.M)
        end = m.end() + nxt.start() if nxt else len(old)
        new = old[:m.start()] + body + ("\n" + old[end:] if nxt else "")
    path.write_text(new)

"""What a CLI printed on stderr, less the plain-mode progress heartbeat.

Without a terminal a long step prints ``<what>: running (<s> s)`` every few seconds; on a
loaded machine such a line can precede an error, which is still the one line that says
what is wrong.
"""

from __future__ import annotations

import re

HEARTBEAT = re.compile(r"^\S.*: running \(\d+\.\d s\)$")


def message_lines(stderr: str) -> list[str]:
    """The non-empty stderr lines that are not progress heartbeats."""
    return [ln for ln in stderr.strip().splitlines() if ln.strip() and not HEARTBEAT.match(ln)]

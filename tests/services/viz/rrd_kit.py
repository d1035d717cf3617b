"""Reading .rrd files in tests through the ``rerun`` CLI of the venv (``rrd verify``, ``rrd print``)."""

from __future__ import annotations

import re
import subprocess
import sys
from collections import Counter
from pathlib import Path

RERUN = Path(sys.executable).with_name("rerun")


def rerun_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(RERUN), *args], capture_output=True, text=True, timeout=60)


def entity_rows(rrd: Path) -> Counter:
    """Rows logged per entity path, from ``rerun rrd print``."""
    verified = rerun_cli("rrd", "verify", str(rrd))
    assert verified.returncode == 0, verified.stdout + verified.stderr
    printed = rerun_cli("rrd", "print", str(rrd))
    assert printed.returncode == 0, printed.stderr
    rows: Counter = Counter()
    for match in re.finditer(r"with (\d+) rows \([^)]*\) - (/\S+) - data columns", printed.stdout):
        rows[match.group(2)] += int(match.group(1))
    return rows

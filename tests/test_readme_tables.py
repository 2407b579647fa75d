"""The README's topic and parameter tables are the ones the code defines (scripts/readme_tables.py)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_readme_tables_match_the_code():
    tables = subprocess.run([sys.executable, str(ROOT / "scripts" / "readme_tables.py")], capture_output=True,
                            text=True, check=True).stdout.strip()
    readme = (ROOT / "README.md").read_text()
    assert tables in readme, "README tables are stale: python scripts/readme_tables.py, paste after the marker"

"""The README's picture of the view: a 6-aircraft `fly --view` of 2D run 1 in headless
Chromium, taken once the swarm has flown ``AT_S`` seconds (`make view-image`).

    .venv/bin/python -m tests.integration.view.screenshot docs/images/view.png
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tests.integration.view.chromium import Browser

ROOT = Path(__file__).resolve().parents[3]
AT_S = 42.0


def main(out: str) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "swarm_guidance", "fly",
               str(ROOT / "scenarios" / "thesis" / "2d-run1.toml"), "--out", f"{tmp}/fly",
               "--duration", str(AT_S + 20), "--quiet", "--no-figures", "--base-port", "45760",
               "--view", "127.0.0.1:0"]  # fmt: skip
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
        try:
            url = next(line.split()[1] for line in p.stdout  # type: ignore[union-attr]
                       if line.startswith("view: "))  # fmt: skip
            with Browser(width=1380, height=930) as b:
                b.goto(url)
                b.wait_for(lambda d: float(d.get("t", "0")) >= AT_S, 120)
                time.sleep(0.2)
                b.screenshot(Path(out))
        finally:
            p.terminate()
            p.wait(timeout=30)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else str(ROOT / "docs/images/view.png")))

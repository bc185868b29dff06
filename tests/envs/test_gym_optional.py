"""gymnasium / seals / imitation stay optional: the bridge and the plug-in import without them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_bridge_and_plugin_do_not_import_the_gym_extra():
    code = (
        "import sys, salnet, salnet.envs.gym, salnet.experiments.gym; "
        "print(sorted(m for m in ('gymnasium', 'seals', 'imitation') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
        env={"PYTHONPATH": str(ROOT), "PATH": ""},
    )
    assert out.stdout.strip() == "[]", out.stdout + out.stderr

"""The examples run as documented."""

import subprocess
import sys
from pathlib import Path

from .waiting import HANG_S

ROOT = Path(__file__).parent.parent


def test_scripted_campaign_example_runs(tmp_path):
    out = subprocess.run([sys.executable, str(ROOT / "examples" / "scripted_campaign.py"), str(tmp_path)],
                         capture_output=True, text=True, timeout=HANG_S)  # a hang guard only
    assert out.returncode == 0, out.stderr
    assert "sweep-0.1s: 16 samples" in out.stdout and "retro theta_i   70 deg" in out.stdout
    assert (tmp_path / "retro" / "journal.sqlite").exists()

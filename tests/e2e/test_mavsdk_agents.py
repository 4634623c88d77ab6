"""The agent's MAVSDK backend in the distributed system, and connection-string translation."""

import subprocess
import sys
from pathlib import Path

from rhodec_mav.runtime.mavsdk_backend import mavsdk_url

REPO = Path(__file__).resolve().parents[2]


def test_pymavlink_connection_strings_become_mavsdk_urls():
    assert mavsdk_url("udpout:127.0.0.1:14550") == "udpout://127.0.0.1:14550"
    assert mavsdk_url("udpin:0.0.0.0:14540") == "udpin://0.0.0.0:14540"
    assert mavsdk_url("udp:0.0.0.0:14540") == "udpin://0.0.0.0:14540"
    assert mavsdk_url("tcp:10.0.0.2:5760") == "tcpout://10.0.0.2:5760"
    assert mavsdk_url("/dev/ttyACM0,57600") == "serial:///dev/ttyACM0:57600"
    assert mavsdk_url("udpout://127.0.0.1:1") == "udpout://127.0.0.1:1"


def test_demo_with_mavsdk_agents_equals_the_simulator(tmp_path):
    text = (REPO / "missions" / "two_mav_tracking.toml").read_text()
    text = text.replace("[runtime]\n", '[runtime]\nmavlink_backend = "mavsdk"\n', 1)
    mission = tmp_path / "mavsdk.toml"
    mission.write_text(text)
    out = subprocess.run(
        [sys.executable, "-m", "rhodec_mav.cli.main", "demo", "--mission", str(mission),
         "--period", "0", "--steps", "9"],
        capture_output=True, text=True, timeout=120, cwd=REPO,
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert "joint actions and total EQUAL" in out.stdout
    assert "steps on policy: 9" in out.stdout

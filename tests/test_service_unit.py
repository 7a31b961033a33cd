"""packaging/safetyd.service: the keys the service contract needs, and ``systemd-analyze verify``."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
UNIT = ROOT / "packaging" / "safetyd.service"


def unit_keys(text: str) -> dict[str, dict[str, list[str]]]:
    """{section: {key: [values]}} of a systemd unit (keys may repeat)."""
    out: dict[str, dict[str, list[str]]] = {}
    section = None
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("["):
            section = line.strip("[]")
            out.setdefault(section, {})
            continue
        k, v = line.split("=", 1)
        out[section].setdefault(k.strip(), []).append(v.strip())
    return out


def test_unit_is_type_notify_with_watchdog_reload_restart_and_hardening():
    s = unit_keys(UNIT.read_text())["Service"]
    assert s["Type"] == ["notify"]
    assert s["NotifyAccess"] == ["main"]
    watchdog = s["WatchdogSec"][0]
    assert watchdog.endswith("s") and float(watchdog[:-1]) > 0
    assert s["ExecReload"] == ["/bin/kill -HUP $MAINPID"]
    assert s["ExecStart"][0].split()[1:3] == ["run", "--config"]
    assert s["Restart"] == ["on-failure"]
    assert s["RestartPreventExitStatus"] == ["2"]         # bad input: a restart would not help
    for key, want in {"NoNewPrivileges": "yes", "ProtectSystem": "strict", "ProtectHome": "yes",
                      "PrivateTmp": "yes", "StateDirectory": "safetyd", "KillSignal": "SIGTERM"}.items():
        assert s[key] == [want], key
    assert "localhost" in s["IPAddressAllow"][0] and s["IPAddressDeny"] == ["any"]


def _safetyd_executable() -> str | None:
    cand = Path(sys.executable).parent / "safetyd"
    return str(cand) if cand.exists() else shutil.which("safetyd")


@pytest.mark.skipif(shutil.which("systemd-analyze") is None,
                    reason="systemd-analyze is not installed (apt-get install systemd); the unit is not verified here")
def test_systemd_analyze_verify_accepts_the_unit_without_warnings(tmp_path):
    exe = _safetyd_executable()
    if exe is None:
        pytest.skip("no installed safetyd entry point to put in ExecStart (pip install -e .)")
    # verify checks that ExecStart's binary exists: point it at this checkout's entry point
    text = UNIT.read_text().replace("/usr/bin/safetyd", exe)
    assert text != UNIT.read_text()
    unit = tmp_path / "safetyd.service"
    unit.write_text(text)
    r = subprocess.run(["systemd-analyze", "verify", "--man=no", str(unit)], capture_output=True, text=True,
                       timeout=60)
    output = (r.stdout + r.stderr).strip()
    ours = [l for l in output.splitlines() if "safetyd" in l]
    assert r.returncode == 0, output
    assert ours == [], output                 # unknown keys or bad values are warnings with exit 0


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_systemd_analyze_verify_catches_a_misspelt_key(tmp_path):
    """The check above can fail: a unit with a typo is reported."""
    exe = _safetyd_executable() or "/bin/true"
    unit = tmp_path / "safetyd.service"
    unit.write_text(UNIT.read_text().replace("/usr/bin/safetyd", exe).replace("ProtectHome=", "ProtectHomme="))
    r = subprocess.run(["systemd-analyze", "verify", "--man=no", str(unit)], capture_output=True, text=True,
                       timeout=60)
    assert "ProtectHomme" in r.stdout + r.stderr

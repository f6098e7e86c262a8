"""Reading data stays light: ``import wifislam.data`` and ``load`` must not import JAX."""

import subprocess
import sys

import pytest

_CHECK = """
import sys
import wifislam.data
trace = wifislam.data.load(sys.argv[1])
import wifislam
wifislam.load(sys.argv[1])
heavy = sorted(m for m in ("jax", "jaxlib", "optax") if m in sys.modules)
print(",".join(heavy) or "none")
"""


def _modules_after_loading(path) -> str:
    result = subprocess.run([sys.executable, "-c", _CHECK, str(path)], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return result.stdout.strip()


def test_loading_a_file_does_not_import_jax(tmp_path):
    path = tmp_path / "scans.txt"
    path.write_text("".join(f"{t}.0 aa:00 {t}.0 0.0 -60\n" for t in range(5)))
    assert _modules_after_loading(path) == "none"


@pytest.mark.realdata
def test_loading_the_uw_file_does_not_import_jax(shared_data):
    assert _modules_after_loading(shared_data / "uw_robot_wireless" / "uw-floor.txt") == "none"

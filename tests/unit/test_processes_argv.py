"""`cocarry` children run cocarry's own modules whatever directory the person starts them from."""

from __future__ import annotations

import subprocess
from pathlib import Path

from services.processes import cocarry_argv


def test_a_module_of_the_persons_own_in_the_working_directory_does_not_shadow_cocarrys(tmp_path: Path) -> None:
    # `python -m` puts the working directory first on the module path: a script named sim.py
    # beside a person's data would have been imported instead of cocarry's `sim` package
    (tmp_path / "sim.py").write_text("raise SystemExit('the wrong sim was imported')\n")
    proc = subprocess.run(cocarry_argv("sim", "--help"), cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "usage: cocarry sim" in proc.stdout

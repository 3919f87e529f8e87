"""The scene reference (docs/scenes.md) is generated from the parameter tables the validator uses."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "update_readme.py"


def test_scene_reference_is_current():
    """scripts/update_readme.py --check exits 0 when docs/scenes.md matches scene_reference()."""
    r = subprocess.run([sys.executable, str(SCRIPT), "--check"], capture_output=True, text=True)
    assert r.returncode == 0, "docs/scenes.md is stale: run python scripts/update_readme.py\n" + r.stderr


def test_check_fails_on_a_stale_reference(tmp_path):
    """--check exits 1 when docs/scenes.md differs from scene_reference() (a copy of the repository's
    generator, run against a tree whose docs/scenes.md is out of date)."""
    (tmp_path / "scripts").mkdir()
    (tmp_path / "docs").mkdir()
    (tmp_path / "scripts" / "update_readme.py").write_text(SCRIPT.read_text())
    (tmp_path / "warpsph").symlink_to(ROOT / "warpsph", target_is_directory=True)
    stale = tmp_path / "docs" / "scenes.md"
    stale.write_text((ROOT / "docs" / "scenes.md").read_text().replace("particle_radius", "radius", 1))
    r = subprocess.run([sys.executable, str(tmp_path / "scripts" / "update_readme.py"), "--check"], capture_output=True, text=True)
    assert r.returncode == 1, r.stderr
    assert "stale" in r.stderr

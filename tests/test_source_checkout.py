"""A source checkout: ./rimppl/ shadowing an install finds the checkout's models/ and
programs/ (or says in one line why it cannot), and git ignores what the README's commands write."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_gitignore_covers_what_the_readme_writes():
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    paths = ["data/maze/train.csv", "results/tabular/x.json", "rimppl/tabrim/data/sources.py"]
    out = subprocess.run(["git", "check-ignore", *paths], cwd=ROOT, capture_output=True,
                         text=True)  # fmt: skip
    assert out.stdout.split() == paths[:2]  # the package's own data/ folder stays tracked


_PROBE = """
import sys
# a plain (non-editable) install has no editable finder: drop it to see the source folder alone
sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in repr(f).lower()]
import rimppl.models.reweighters, rimppl.programs
print(rimppl.models.reweighters.__file__)
"""


def test_a_source_folder_that_shadows_the_install(tmp_path):
    shutil.copytree(ROOT / "rimppl", tmp_path / "rimppl",
                    ignore=shutil.ignore_patterns("__pycache__"))  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}

    def probe():
        return subprocess.run([sys.executable, "-c", _PROBE], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=120)  # fmt: skip

    alone = probe()  # rimppl/ without the top-level models/ and programs/: one clear line
    assert alone.returncode == 1
    last = alone.stderr.strip().splitlines()[-1]
    assert last.startswith("ModuleNotFoundError: No module named 'rimppl.models'")
    assert str(tmp_path / "rimppl") in last and "pip install -e ." in last
    for name in ("models", "programs"):  # a whole checkout: its own models and programs
        shutil.copytree(ROOT / name, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__"))
    found = probe()
    assert found.returncode == 0, found.stderr
    assert found.stdout.strip() == str(tmp_path / "models" / "reweighters" / "__init__.py")

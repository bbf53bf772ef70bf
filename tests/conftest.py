"""Fixtures shared by the test modules: the repository root, the tiny sample, the FCLIB problems.

- ``repo_root``: the repository's root folder (``ROOT`` below, for module-level use as well);
- ``tiny_sample``: ``configs/samples/tiny.toml`` generated once per session by
  ``python -m tribogen generate`` (45 bodies, bi-periodic); a path to treat as read-only;
- ``fclib_data``: the folder of FCLIB's problems, ``/work/shared/data/fclib`` or
  ``../shared/data/fclib`` beside the repository; a test asking for it is skipped, naming both
  places, when neither exists.
"""
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TINY_CONFIG = ROOT / "configs" / "samples" / "tiny.toml"
FCLIB_PLACES = (Path("/work/shared/data/fclib"), ROOT.parent / "shared" / "data" / "fclib")


def fclib_folder():
    """The first of ``FCLIB_PLACES`` that is a folder, or None."""
    return next((place for place in FCLIB_PLACES if place.is_dir()), None)


@pytest.fixture(scope="session")
def repo_root():
    return ROOT


@pytest.fixture(scope="session")
def tiny_sample(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny") / "tiny.h5"
    proc = subprocess.run([sys.executable, "-m", "tribogen", "generate", str(TINY_CONFIG), "-o", str(out)],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.fixture(scope="session")
def fclib_data():
    folder = fclib_folder()
    if folder is None:
        pytest.skip("FCLIB problems not found: neither " + " nor ".join(map(str, FCLIB_PLACES)) + " exists")
    return folder


def standin_converge_scene(tmp_path, size):
    """(scene path, free bodies' indices, sample path) of the stand-in engines' converge tests
    (tests/test_comparisons_converge.py, tests/test_converge_cohesion.py): a 3 x 3 x 6 sample,
    the NSCD stand-in scene with YADE at 2.1e9 Pa."""
    from comparisons import synthetic
    from tribogen import formats
    sample = str(tmp_path / "sample.h5")
    groups = synthetic.make_sample(sample, nx=3, ny=3, layers=6, size=size)
    free = [int(i) for i, g in enumerate(groups) if g == 1]
    data = synthetic.scene_dict(sample, "nscd")
    data["yade"] = {"young": 2.1e9}
    path = tmp_path / "scene.toml"
    path.write_text(formats.dump_toml(data))
    return path, free, sample

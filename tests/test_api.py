"""The Python API: the example of docs/api.md runs as written."""

from __future__ import annotations

import re
import shutil

import pytest

from .conftest import REPO, SCENES


def test_the_api_example_runs(tmp_path, monkeypatch):
    text = (REPO / "docs" / "api.md").read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    (tmp_path / "scenes").mkdir()
    for suffix in (".xml", ".toml"):
        shutil.copy(SCENES / f"cuboid{suffix}", tmp_path / "scenes")
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "docs/api.md", "exec"), {})
    assert (tmp_path / "runs" / "cuboid_small" / "mesh_copy.obj").is_file()
    assert (tmp_path / "data" / "cuboid_small" / "transforms.json").is_file()


def test_the_package_exports_the_api():
    import shadowcarve

    for name in ("fit", "synth", "load_dataset", "import_capture", "FitResult"):
        assert callable(getattr(shadowcarve, name)), name
        assert getattr(shadowcarve, name).__doc__


def test_resume_needs_a_folder():
    import shadowcarve
    from shadowcarve.errors import ShadowcarveError

    with pytest.raises(ShadowcarveError, match="resume needs"):
        shadowcarve.fit("scenes/cuboid.xml", resume=True)

"""Process settings: where the persistent compilation cache goes, and when it is off."""

import os

from hyperjax import runtime


def test_cache_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv("HYPERJAX_CACHE_DIR", raising=False)
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert runtime.compilation_cache_dir() == os.path.join(str(tmp_path), "hyperjax", "xla")
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "jax"))
    assert runtime.compilation_cache_dir() == str(tmp_path / "jax")
    monkeypatch.setenv("HYPERJAX_CACHE_DIR", str(tmp_path / "mine"))
    assert runtime.compilation_cache_dir() == str(tmp_path / "mine")
    for off in ("off", "0", "", "None"):
        monkeypatch.setenv("HYPERJAX_CACHE_DIR", off)
        assert runtime.compilation_cache_dir() is None
        assert runtime.enable_compilation_cache() is None


def test_an_unwritable_cache_folder_leaves_the_cache_off(monkeypatch, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("HYPERJAX_CACHE_DIR", str(blocker / "xla"))
    assert runtime.enable_compilation_cache() is None

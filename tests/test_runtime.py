"""Process settings: where the persistent compilation cache goes, and when it is off; what
making the programs cost (compile_times)."""

import os

import jax
import jax.numpy as jnp

from hyperjax import runtime
from hyperjax.engine.simulator import CompileTimes, compile_times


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


def test_compile_times_sees_a_new_program_once_and_in_every_open_block():
    def fresh(x):  # a function no other test compiles
        return jnp.cumsum(jnp.sin(x) * 1.25) - 0.125

    f = jax.jit(fresh)
    x = jnp.arange(13.0)
    with compile_times() as outer:
        with compile_times() as inner:
            f(x).block_until_ready()
        assert inner.executables >= 1 and inner.trace_s > 0 and inner.compile_s > 0
        assert inner.total_s == inner.trace_s + inner.lower_s + inner.compile_s
        with compile_times() as again:
            f(x).block_until_ready()  # the in-memory executable: nothing is made
        assert (again.executables, again.trace_s, again.compile_s) == (0, 0.0, 0.0)
    assert outer.executables == inner.executables and outer.compile_s == inner.compile_s
    total = CompileTimes().add(inner).add(inner)
    assert (total.executables, total.compile_s) == (2 * inner.executables, 2 * inner.compile_s)
    taken = outer.drain()
    assert taken.executables == inner.executables and outer.executables == 0
    assert outer.total_s == 0.0
    with compile_times() as closed:
        pass
    jax.jit(lambda y: y * 3.5 + 1)(x).block_until_ready()
    assert closed.executables == 0  # a closed block adds nothing

"""Process settings: where the persistent compilation cache goes, and when it is off; what
making the programs cost (compile_times); the suite's XLA emitters against the default ones."""

import os
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import SUITE_XLA_FLAG

from hyperjax import runtime
from hyperjax.core.ilf import Family
from hyperjax.core.solvers import PaperSolver
from hyperjax.engine import simulator
from hyperjax.engine.batch import grid
from hyperjax.engine.rollout import RolloutConfig
from hyperjax.engine.simulator import CompileTimes, compile_times

DEFAULT_EMITTERS = "xla_cpu_use_fusion_emitters"  # XLA's default (True) for the command line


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


# ---------------------------------------------------------------- the suite's XLA emitters

# one program per family, V solver, implementation and integrator the suite compiles with the
# loop emitters (conftest.SUITE_XLA_FLAG): noise, delay and sampling channels on
EMITTER_PROGRAMS = (
    dict(controller=Family.HYPEREXPONENTIAL, integrator="euler", sampling="lyapunov"),
    dict(controller=Family.FINITE_TIME, solver=PaperSolver(), integrator="rk4", sampling="zoh"),
    dict(controller=Family.HYPEREXPONENTIAL_FIXED_TIME, integrator="exact", sampling="implicit"),
    dict(controller=Family.HYPEREXPONENTIAL, integrator="euler", sampling="semi_implicit"),
    dict(controller=Family.LINEAR, integrator="euler", sampling="consistent"),
)


def _program_id(parts):
    return f"{parts['controller']}-{parts['sampling']}"


@pytest.mark.parametrize("parts", EMITTER_PROGRAMS, ids=_program_id)
def test_the_suites_emitters_agree_with_the_default_ones(parts, paper_gains):
    """The suite's programs (loop emitters) compute what the command line's (XLA's default
    fusion emitters) compute, to rounding: the suite's checks hold for the product.

    Rounding differences grow along a trajectory as far as the loop amplifies them (with noise,
    delay and sampling the laws chatter), so "to rounding" is the loop's own amplification:
    per metric, the emitters may differ by no more than 10 times the default program's largest
    response over the batch to moving x0 by one unit in its last place, or 1e-13 relative where
    that response is smaller.
    """
    assert SUITE_XLA_FLAG in os.environ["XLA_FLAGS"].split(), (
        "tests/conftest.py sets the suite's emitters before JAX starts; XLA_FLAGS overrode it"
    )
    scen, _ = grid(
        x0=[[1.0, 0.0, 0.0], [0.5, -0.2, 0.1]],
        gains=paper_gains(0.2),
        seeds=[0, 1],
        noise_power=[1e-5],
        delay_steps=[7],
        sample_steps=[5],
        v_min=[1e-9],
    )
    nudged = scen._replace(x0=jnp.nextafter(scen.x0, jnp.inf))
    config = RolloutConfig(steps=600, max_delay_steps=8, noise=True, **parts)
    fn = partial(simulator.rollouts, config)
    suite = jax.jit(fn).lower(scen).compile()
    default = jax.jit(fn, compiler_options={DEFAULT_EMITTERS: True}).lower(scen).compile()
    # the two really are different compilations (the option reaches XLA)
    assert suite.as_text() != default.as_text()
    ours, theirs, moved = suite(scen)[0], default(scen)[0], default(nudged)[0]
    differed, ratio = 0, 0.0
    for name, a, b, c in zip(ours._fields, ours, theirs, moved, strict=True):
        a, b, c = np.asarray(a), np.asarray(b), np.asarray(c)
        differed += not np.array_equal(a, b, equal_nan=True)
        if a.dtype.kind != "f":
            np.testing.assert_array_equal(a, b, err_msg=name)
            continue
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=name)
        a, b, c = (np.nan_to_num(v) for v in (a, b, c))
        response = np.max(np.abs(c - b))
        bound = np.maximum(10 * response, 1e-13 * np.abs(b))
        assert np.all(np.abs(a - b) <= bound), (name, a - b, response)
        ratio = max(ratio, float(np.max(np.abs(a - b)) / max(response, 1e-300)))
    print(f"{differed} metric arrays differ; at most {ratio:.2g} x a one-ulp move of x0")

"""The README's Python examples run as written, and what they print is right.

The printed numbers are checked against independent computations (scipy generalised
eigenvalues for the certified rates, brentq for V, numpy for the control and for the linear
loop), not against the package.
"""

import contextlib
import functools
import io
import re
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import brentq

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


@functools.cache
def run_block(index):
    """Run README python block ``index`` once; return (its namespace, its stdout)."""
    namespace = {}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(BLOCKS[index], f"README.md[python block {index}]", "exec"), namespace)
    return namespace, out.getvalue()


def _closed_loop(K):
    K = np.asarray(K, dtype=float).reshape(-1)
    n = K.shape[0]
    A_cl = np.diag(np.ones(n - 1), k=1)
    A_cl[n - 1] += K
    return A_cl


def scipy_rates(P, K, mu):
    """(largest a, largest gamma) with P A_cl + A_cl'P + a P <= 0, resp. + gamma (HP + PH) <= 0."""
    P = np.asarray(P, dtype=float)
    n = P.shape[0]
    A_cl = _closed_loop(K)
    S = -(P @ A_cl + A_cl.T @ P)
    H = np.diag([1.0 + (n - i) * mu for i in range(1, n + 1)])
    a = scipy.linalg.eigh(S, P, eigvals_only=True)[0]
    gamma = scipy.linalg.eigh(S, H @ P + P @ H, eigvals_only=True)[0]
    return a, gamma


def test_readme_has_examples():
    assert len(BLOCKS) >= 2


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_example_runs(index):
    assert run_block(index)[1].strip()  # every example prints its result


def test_first_example_prints_independently_computed_values():
    from hyperjax.design.presets import PAPER_K, PAPER_P

    namespace, out = run_block(0)
    lines = out.strip().splitlines()
    assert len(lines) == 3
    # line 1: design rate and certified HE rate of the LMI design (mu = 0.5, |K| <= 10)
    rate, certified = map(float, lines[0].split())
    design = namespace["design"]
    _, gamma = scipy_rates(design.P, design.K, 0.5)
    assert certified == pytest.approx(gamma, rel=1e-10)
    assert 0.0 < rate <= certified * (1 + 1e-6)
    assert np.linalg.norm(design.K) <= 10.0 * (1 + 1e-6)
    # line 2: the paper's P, K are certified for mu = 0.2, with scipy's rates
    valid, a_txt, g_txt = lines[1].split()
    a, gamma = scipy_rates(PAPER_P, PAPER_K, 0.2)
    assert valid == "True" and a > 0 and gamma > 0
    assert float(a_txt) == pytest.approx(a, rel=1e-10)
    assert float(g_txt) == pytest.approx(gamma, rel=1e-10)
    # line 3: ln V and u at x from brentq on x' D(l) P D(l) x = 1 (HE inner branch, mu = 0.2)
    log_v, u = map(float, lines[2].split())
    mu = 0.2
    x = np.array([0.3, -0.1, 0.05])
    assert x @ PAPER_P @ x < 1.0
    q = 1.0 + np.array([2.0, 1.0, 0.0]) * mu

    def residual(l):
        z = x * l**q
        return z @ PAPER_P @ z - 1.0

    l = brentq(residual, 1.0, 1e3, xtol=1e-15, rtol=4 * np.finfo(float).eps)
    assert log_v == pytest.approx(np.log((np.e - 1.0) / np.expm1(l)), rel=1e-10)
    assert u == pytest.approx(l ** (mu - 1.0) * PAPER_K @ (x * l**q), rel=1e-10)


def test_second_example_table():
    from hyperjax.design.presets import PAPER_K

    namespace, out = run_block(1)
    cols = ["x0_1", "delay_steps", "linear", "finite_time", "hyperexponential"]
    table = namespace["table"]
    assert out.strip() == str(table[cols]).strip()  # what is printed is the table
    rows = {(r.x0_1, r.delay_steps): r for r in table[cols].itertuples()}
    assert set(rows) == {(1.0, 0), (1.0, 50), (0.5, 0), (0.5, 50)}
    values = table[cols[2:]].to_numpy()
    assert np.all(np.isfinite(values)) and np.all(values > 0)
    # the linear loop is linear: halving x0 halves the tail, with or without delay
    for delay in (0, 50):
        assert rows[0.5, delay].linear == pytest.approx(0.5 * rows[1.0, delay].linear, rel=1e-9)
    # linear, no delay: max |expm(A_cl t) x0| over the tail t in [2.5, 3] (Euler: within 1%)
    A_cl = _closed_loop(PAPER_K)
    x, step = scipy.linalg.expm(2.5 * A_cl)[:, 0], scipy.linalg.expm(1e-3 * A_cl)
    tail = 0.0
    for _ in range(501):
        tail, x = max(tail, np.linalg.norm(x)), step @ x
    assert rows[1.0, 0].linear == pytest.approx(tail, rel=1e-2)
    # x0 = (0.5, 0, 0) starts inside x'Px < 1, where FT and HE are the same feedback
    assert rows[0.5, 0].finite_time == pytest.approx(rows[0.5, 0].hyperexponential, rel=1e-9)


def test_perturbed_scenario_example_matches_the_numpy_reference():
    """Block 2: a matched disturbance and saturation; checked against "
    "hyperjax.analysis.reference."""
    from hyperjax.analysis.reference import reference_rollout

    namespace, out = run_block(2)
    tail_max, max_u = (float(v) for v in out.split())
    ref = reference_rollout(
        namespace["cfg"],
        [0.5, 0.0, 0.0],
        namespace["gains"],
        input_disturbance=0.2,
        u_max=2.0,
    )
    assert max_u <= 2.0
    assert tail_max == pytest.approx(ref["tail_max_norm"], rel=1e-9)
    assert max_u == pytest.approx(ref["max_abs_u"], rel=1e-9)


def test_the_set_up_commands_run_on_a_fresh_clone():
    """The two set-up commands as a fresh clone meets them: the main job's sweep parses, and if
    its output folder is one the repository commits (it holds output there), the command says
    what to do with it (--overwrite or --resume), else the output guard refuses it (exit 2);
    the test command is the one .ci/run runs."""
    from hyperjax.cli import build_parser

    root = README.parent
    setup = README.read_text().split("## Set-up", 1)[1].split("\n## ", 1)[0]
    commands = re.findall(r"```bash\n(.*?)```", setup, flags=re.S)
    assert len(commands) == 2, commands
    main_job = commands[0].strip().split("&&")[-1].split()
    assert main_job[:2] == ["hyperjax", "sweep"]
    args = build_parser().parse_args(main_job[1:])
    config = root / args.config
    assert config.is_file()
    from hyperjax.studies.config import load_config

    out = Path(args.out) if args.out else root / "results" / load_config(config).name
    out = out if out.is_absolute() else root / out
    if out.is_dir() and any(out.iterdir()):
        assert args.overwrite or args.resume, f"{out} holds committed output: {main_job}"
    ci = (root / ".ci" / "run").read_text()
    assert "python -m pytest" in commands[1] and "python -m pytest" in ci

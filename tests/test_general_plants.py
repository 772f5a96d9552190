"""General controllable plants through their canonical form, on the three shipped plants
(configs/servo.yaml, cartpole.yaml, mimo.yaml): canonical form and block homogeneity, the
LMI designs' certificates (checked again by scipy), the Lyapunov decrease margins along
simulated states, the JAX rollout against the numpy reference metric by metric (noise, delay
and model uncertainty on the real plant), the laws with block weights against the reference's
and Corollary 1's identity, the chain as a user plant, python-control input."""

from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from test_reference_channels import run_rows

from hyperjax.analysis.reference import as_reference_gains, control, reference_rollout
from hyperjax.core.canonical import block_chain, from_state_space, homogeneity_residuals
from hyperjax.core.controllers import feedback
from hyperjax.core.ilf import Family, make_gains, with_blocks
from hyperjax.core.plant import chain, fixed_time_weights, weights
from hyperjax.core.solvers import ExactSolver, PaperSolver
from hyperjax.design.lyapunov import decrease_margins
from hyperjax.engine.rollout import RolloutConfig, make_scenario
from hyperjax.studies.config import load_config
from hyperjax.studies.plan import build_designs, plan

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = {"servo": (3,), "cartpole": (4,), "mimo": (3, 1)}


@pytest.fixture(scope="module")
def shipped():
    """{name: (config, plant, canonical form, certified design)} of the shipped plants."""
    out = {}
    for name in SHIPPED:
        cfg = load_config(ROOT / "configs" / f"{name}.yaml")
        (_, design), *_ = build_designs(cfg)
        out[name] = (cfg, cfg.plant.linear_plant(), cfg.plant.canonical(), design)
    return out


def test_shipped_plants_and_their_canonical_forms(shipped):
    eig = {k: np.linalg.eigvals(v[1].A) for k, v in shipped.items()}
    # the servo has a real stable open-loop pole besides the integrator, the cart-pole an
    # unstable one: neither is a chain, and both become one block in canonical coordinates
    assert np.min(eig["servo"].real) < -1.0 and np.all(np.abs(eig["servo"].imag) == 0)
    assert np.max(eig["cartpole"].real) > 4.0
    for name, (cfg, plant, cf, _) in shipped.items():
        assert not plant.is_chain and cf.indices == SHIPPED[name], name
        assert cf.residual < 1e-10 and cf.cond_T < 1e3
        assert max(homogeneity_residuals(cf.indices, 0.5, nu=0.5).values()) < 1e-14
        assert cfg.plant.blocks == (None if len(cf.indices) == 1 else cf.indices)


def test_shipped_designs_are_certified_for_their_block_form(shipped):
    for name, (_, _, cf, d) in shipped.items():
        cert = d.certificate
        assert cert.valid and cert.hyperexponential_rate >= d.rate * (1 - 1e-6), name
        blocks = cf.indices if cf.m > 1 else None
        assert cert.blocks == blocks
        # scipy generalised eigenvalues on the block chain (A_c, B_c) with the block weights
        A_c, B_c = cf.matrices()
        K = np.reshape(d.K, (cf.m, cf.n))
        A_cl = A_c + B_c @ K
        S = -(d.P @ A_cl + A_cl.T @ d.P)
        H = np.diag(weights(cf.indices if cf.m > 1 else cf.n, d.mu))
        he = scipy.linalg.eigh(S, H @ d.P + d.P @ H, eigvals_only=True)[0]
        ft = scipy.linalg.eigh(S, d.P, eigvals_only=True)[0]
        assert he == pytest.approx(cert.hyperexponential_rate, rel=1e-8)
        assert ft == pytest.approx(cert.finite_time_rate, rel=1e-8)
        # the gain bound of the config, as a spectral norm of K [m, n]
        assert np.linalg.norm(K, 2) <= 30.0 * (1 + 1e-6)


def test_mimo_fixed_time_design_is_certified_with_block_weights():
    from hyperjax.design import lmi

    d = lmi.design_hyperexponential_fixed_time(4, 0.5, 0.5, rate=0.2, blocks=(3, 1))
    p = fixed_time_weights((3, 1), 0.5)
    assert p.tolist() == [1.0, 1.5, 2.0, 2.0]  # every block ends on 1 + (N - 1) nu
    Hbar = np.diag(p)
    assert np.linalg.eigvalsh(Hbar @ d.P + d.P @ Hbar)[0] == pytest.approx(
        d.certificate.fixed_time_min_eig, rel=1e-10
    )
    assert d.K.shape == (2, 4) and d.certificate.valid


@pytest.mark.parametrize("name", list(SHIPPED))
def test_lyapunov_margins_along_simulated_states(name, shipped):
    """HE decrease (C7 outside z'Pz < 1, C6 inside) along the reference's closed loop of the
    real plant (one compiled margin program per plant)."""
    cfg, plant, cf, d = shipped[name]
    cert = d.certificate
    g = make_gains(d.P, d.K, d.mu)
    rc = RolloutConfig(
        n=plant.n, controller="hyperexponential", dt=5e-3, steps=300, tail_steps=10,
        integrator="exact", plant=plant, canonical=cf,
    )  # fmt: skip
    # start on z'Pz = 4, outside the ellipsoid, so that both branches (C7 then C6) are visited
    z_dir = cf.to_canonical(np.asarray(cfg.grid.x0[0]))
    x0 = np.asarray(cfg.grid.x0[0]) * 2.0 / np.sqrt(z_dir @ d.P @ z_dir)
    xs = reference_rollout(rc, x0, g, trace=True)["trace"]["x"][::3]
    zs = cf.to_canonical(xs)
    zpz = np.einsum("ij,jk,ik->i", zs, d.P, zs)
    assert zpz[0] > 1 and zpz[-1] < 1
    he = dict(rate=cert.hyperexponential_rate, c2=cert.finite_time_rate / 2, plant=plant)
    assert np.min(decrease_margins("hyperexponential", xs, g, canonical=cf, **he)) >= -1e-9
    # a gain the certificate does not cover breaks the inequality: the check can fail
    wrong = make_gains(d.P, np.asarray(d.K) * 0.2, d.mu)
    assert np.min(decrease_margins("hyperexponential", xs, wrong, canonical=cf, **he)) < -1e-3


def test_mimo_and_servo_rollouts_match_the_reference(shipped):
    """JAX and numpy, metric by metric, with the channels acting on the real plant."""
    for name, family, solver, integrator in (
        ("mimo", "hyperexponential", ExactSolver(), "euler"),
        ("servo", "finite_time", PaperSolver(steps_per_update=2), "exact"),
    ):
        cfg, plant, cf, d = shipped[name]
        n = plant.n
        rc = RolloutConfig(
            n=n, controller=family, solver=solver, dt=2e-3, steps=300, tail_steps=50,
            integrator=integrator, plant=plant, canonical=cf, trace_every=1, noise=True,
            max_delay_steps=3, channels=("uncertainty",),
        )  # fmt: skip
        g = make_gains(d.P, d.K, d.mu)
        x0 = np.asarray(cfg.grid.x0[0])
        dA = cfg.uncertainty().sample(n, 1.0, 3)
        rows = {
            "nominal": make_scenario(x0, g, sample_steps=2),
            "noise_delay": make_scenario(
                x0, g, seed=1, noise_power=1e-9, noise_hold_steps=2, delay_steps=3
            ),
            "uncertainty": make_scenario(0.5 * x0, g, delta_A=dA, input_gain=1.2, delay_steps=1),
        }
        refs = run_rows(rc, rows, paper=isinstance(solver, PaperSolver))
        log_v = refs["nominal"]["trace"]["log_v"]
        assert log_v[-1] < log_v[0] - 1.0, name  # V decays along the nominal loop
        if name == "mimo":  # both inputs act
            u = refs["nominal"]["trace"]["u_applied"]
            assert u.shape == (rc.steps, 2) and np.all(np.max(np.abs(u), axis=0) > 0.05)


def test_the_chain_given_as_matrices_is_the_chain(tmp_path):
    text = (ROOT / "configs" / "default.yaml").read_text()
    A, B = np.eye(3, k=1).tolist(), [[0.0], [0.0], [1.0]]
    as_matrices = tmp_path / "chain.yaml"
    as_matrices.write_text(text.replace("plant: {n: 3}", f"plant: {{A: {A}, B: {B}}}"))
    p_n = plan(load_config(ROOT / "configs" / "default.yaml", ["grid.seeds=1"]))
    p_ab = plan(load_config(as_matrices, ["grid.seeds=1"]))
    # the same static programs (hence the same compiled code and bit-identical metrics)
    assert [c.rollout for c in p_ab.combos] == [c.rollout for c in p_n.combos]
    assert all(c.rollout.canonical is None and c.rollout.plant == chain(3) for c in p_ab.combos)


def test_from_state_space_takes_a_python_control_system(shipped):
    control = pytest.importorskip("control")
    _, plant, cf, _ = shipped["mimo"]
    sys = control.ss(plant.A, plant.B, np.eye(4)[:2], np.zeros((2, 2)))
    got_plant, got_cf, C = from_state_space(sys)
    assert got_plant == plant and got_cf == cf and C.shape == (2, 4)
    with pytest.raises(ValueError, match="continuous-time"):
        from_state_space(control.c2d(sys, 0.1))


def test_block_laws_match_the_reference_and_corollary_1s_identity(rng):
    """The JAX laws with block weights equal reference.control on (3, 1) blocks, every family
    and branch; the fixed-time outer law satisfies Dbar(l)(A_c z + B_c u) = l^-nu (A_c + B_c K)
    Dbar(l) z with l = 1/V, which fixes its exponent 1 + N nu (N = 3, the longest block)."""
    blocks, mu, nu = (3, 1), 0.5, 0.4
    A_c, B_c = block_chain(blocks)
    K = rng.standard_normal((2, 4))
    g = with_blocks(make_gains(np.eye(4), K, mu, nu), blocks)
    ref = as_reference_gains(g)
    for family in Family:
        for outer in (False, True):
            for _ in range(2):
                z, log_v = rng.standard_normal(4), rng.uniform(-3.0, 3.0)
                got = np.asarray(feedback(family, jnp.asarray(log_v), jnp.asarray(outer), z, g))
                want = control(family, log_v, outer, z, ref, blocks)
                np.testing.assert_allclose(got, want, rtol=1e-13, err_msg=f"{family} {outer}")
    p = fixed_time_weights(blocks, nu)
    for _ in range(3):
        z, log_v = rng.standard_normal(4), rng.uniform(-3.0, 3.0)
        u = control(Family.HYPEREXPONENTIAL_FIXED_TIME, log_v, True, z, ref, blocks)
        dbar = np.exp(-p * log_v)  # Dbar(l), l = 1/V
        lhs = dbar * (A_c @ z + B_c @ u)
        rhs = np.exp(nu * log_v) * ((A_c + B_c @ K) @ (dbar * z))
        np.testing.assert_allclose(lhs, rhs, rtol=1e-12)


def test_the_sweep_outputs_report_cond_T(shipped):
    """The resolved config's provenance and the report's plant line carry cond(T); a plant
    whose best form is still ill conditioned gets a warning on that line."""
    from hyperjax.studies.report import _plant_line
    from hyperjax.studies.sweep import provenance

    cfg, _, cf, _ = shipped["mimo"]
    form = provenance(cfg)["canonical_form"]
    assert form == {"indices": [3, 1], "input_order": [1, 2], "cond_T": pytest.approx(cf.cond_T)}
    assert f"cond(T) = {cf.cond_T:.3g})" in _plant_line(cfg) and "Warning" not in _plant_line(cfg)
    assert "canonical_form" not in provenance(load_config(ROOT / "configs" / "default.yaml"))
    # the chain in x = D z, D = diag(1, 1e-4, 1e-8): cond(T) = 1e8
    D = np.diag([1.0, 1e-4, 1e-8])
    A, B = D @ np.eye(3, k=1) @ np.linalg.inv(D), D @ np.eye(3)[:, [2]]
    bad = cfg.model_copy(
        update={
            "plant": cfg.plant.model_copy(
                update={"A": A.tolist(), "B": B.tolist(), "C": None, "uncertainty": None}
            )
        }
    )
    with pytest.warns(UserWarning, match="cond"):
        line = _plant_line(bad)
    assert "**Warning**: cond(T) is above 1e+06" in line and "8 of float64" in line

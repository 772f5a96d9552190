"""Stored designs: the gains a study used, written beside its tables and read back exactly.

An LMI design is the output of a conic solver: the same config gives a P that differs in its
last digits (1e-9 to 1e-5 relative) from one machine, BLAS or solver version to the next, and
rounding cannot fix that (some entries always sit next to a rounding boundary). So a study
records its designs instead: ``designs.yaml`` holds, per level of the design axis, P, K, mu,
nu, the design kind and rate, and the certificate's margins, every float written as its
shortest round-trip decimal (Python's ``repr``), so that reading the file gives the same
float64 bits. Two ways to reuse it:

- ``hyperjax sweep --resume`` reuses ``DIR/chunks/designs.yaml`` (a resumed study never mixes
  designs: every chunk file also names the digest of the designs it was computed with);
- a config names it as its design source, ``design: {stored: DIR/designs.yaml}`` (every entry,
  in order) or ``{stored: ..., entry: LABEL}``; or gives one design explicitly,
  ``design: {P: [[...]], K: [[...]], mu: 0.5}``.

Either way the design is certified again (``hyperjax.design.certify``) against the plant
before it is used, and refused (exit status 2) if its shapes do not fit the plant, its
certificate fails, or it no longer meets the rate it claims.

Example:
    >>> text = designs_text(plan.designs, blocks=None, config_hash=plan.hash)  # doctest: +SKIP
    >>> [e.label for e in read_designs("results/mimo/designs.yaml")]      # doctest: +SKIP
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hyperjax import __version__
from hyperjax.core.plant import LinearPlant, chain
from hyperjax.design.certify import certify
from hyperjax.design.presets import Design
from hyperjax.errors import CertificateError, ConfigError, HyperjaxError, InvalidParameterError
from hyperjax.studies.config_yaml import dump_yaml, parse_yaml

DESIGNS_FILE = "designs.yaml"
_TAG = "hyperjax designs"
# the certified rate may fall short of the rate a stored design claims by this much (round-off)
RATE_RTOL = 1e-6
# kinds whose rate is the finite-time rate a (the others': the hyperexponential gamma)
FINITE_TIME_RATE_KINDS = ("finite_time", "preset", "upgrade", "given")
# a designs file is a few kilobytes per design
MAX_DESIGNS_BYTES = 1_000_000


@dataclass(frozen=True)
class StoredDesign:
    """One entry of a designs file.

    Attributes:
        label: the design axis label it was used under.
        kind: how it was made: an LMI kind, 'preset', 'upgrade' or 'given'.
        mu: homogeneity degree.
        nu: Corollary 1's nu (None: none).
        rate: the rate the design claims (None: only the certificate).
        P: [n, n] float64.
        K: [n] or [m, n] float64, as the design returned it.
        name: the design's description.
    """

    label: str
    kind: str
    mu: float
    nu: float | None
    rate: float | None
    P: np.ndarray
    K: np.ndarray
    name: str = ""


def _floats(a) -> list:
    """An array as nested lists of Python floats (written by repr: they read back exactly)."""
    return np.asarray(a, dtype=np.float64).tolist()


def _number(v) -> float | None:
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def design_record(label: str, d: Design) -> dict:
    """Return one designs-file entry of a Design (plain YAML-ready data)."""
    c = d.certificate
    return {
        "label": label,
        "kind": d.rate_kind,
        "name": d.name,
        "mu": float(d.mu),
        "nu": _number(d.nu),
        "rate": _number(d.rate),
        "solver_status": d.solver_status,
        "P": _floats(d.P),
        "K": _floats(d.K),
        "certificate": {
            "P_min_eig": _number(c.P_min_eig),
            "P_max_eig": _number(c.P_max_eig),
            "HP_min_eig": _number(c.HP_min_eig),
            "finite_time_rate": _number(c.finite_time_rate),
            "hyperexponential_rate": _number(c.hyperexponential_rate),
            "fixed_time_min_eig": _number(c.fixed_time_min_eig),
        },
    }


def designs_text(
    designs: list[tuple[str, Design]], *, blocks: tuple[int, ...] | None, config_hash: str
) -> str:
    """Return the designs file of a study: (label, Design) per level of its design axis."""
    data = {
        "kind": "designs",
        "hyperjax_version": __version__,
        "config_hash": config_hash,
        "blocks": None if blocks is None else list(blocks),
        "designs": [design_record(label, d) for label, d in designs],
    }
    head = (
        f"# {_TAG}: P, K, mu of every design this study used; floats are written as their\n"
        "# shortest round-trip decimals, so they read back bit for bit. Reuse them with\n"
        "# design: {stored: THIS_FILE} (certified again before use), or sweep --resume.\n"
    )
    return head + dump_yaml(data)


@dataclass(frozen=True)
class DesignsFile:
    """A designs file read back: its config hash, block structure and entries."""

    path: Path
    config_hash: str | None
    blocks: tuple[int, ...] | None
    entries: tuple[StoredDesign, ...]

    def pick(self, entry: str | None) -> tuple[StoredDesign, ...]:
        """Return every entry (entry None) or the one labelled ``entry``."""
        if entry is None:
            return self.entries
        for e in self.entries:
            if e.label == entry:
                return (e,)
        labels = ", ".join(repr(e.label) for e in self.entries)
        raise ConfigError(f"{self.path}: no design labelled {entry!r}; it holds {labels}")


def _matrix(value, what: str, where: str) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: {what} must be a matrix of numbers") from None
    if a.ndim not in (1, 2) or a.size == 0 or not np.all(np.isfinite(a)):
        raise ConfigError(f"{where}: {what} must be a finite [rows, columns] matrix")
    return a


def read_designs(path: str | Path) -> DesignsFile:
    """Read a designs file (``designs_text``); ConfigError names the path and what is wrong."""
    path = Path(path)
    try:
        if path.stat().st_size > MAX_DESIGNS_BYTES:
            raise ConfigError(f"{path}: larger than {MAX_DESIGNS_BYTES} bytes: not a designs file")
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(
            f"{path}: cannot read the stored designs ({exc.strerror or exc})"
        ) from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a text file: not a designs file") from None
    data, _ = parse_yaml(text, str(path))
    if not isinstance(data, dict) or data.get("kind") != "designs" or "designs" not in data:
        raise ConfigError(
            f"{path}: not a designs file (one is written as designs.yaml by every sweep)"
        )
    raw = data["designs"]
    if not isinstance(raw, list) or not raw:
        raise ConfigError(f"{path}: 'designs' must be a non-empty list")
    entries = []
    for i, item in enumerate(raw):
        where = f"{path}: designs[{i}]"
        if not isinstance(item, dict):
            raise ConfigError(f"{where}: must be a mapping with label, kind, mu, P, K")
        missing = [k for k in ("label", "kind", "mu", "P", "K") if k not in item]
        if missing:
            raise ConfigError(f"{where}: {', '.join(missing)} missing")
        try:
            mu = float(item["mu"])
            nu = None if item.get("nu") is None else float(item["nu"])
            rate = None if item.get("rate") is None else float(item["rate"])
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: mu, nu and rate must be numbers") from None
        entries.append(
            StoredDesign(
                label=str(item["label"]),
                kind=str(item["kind"]),
                mu=mu,
                nu=nu,
                rate=rate,
                P=_matrix(item["P"], "P", where),
                K=_matrix(item["K"], "K", where),
                name=str(item.get("name", "")),
            )
        )
    labels = [e.label for e in entries]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"{path}: design labels must be distinct, got {labels}")
    blocks = data.get("blocks")
    return DesignsFile(
        path,
        None if data.get("config_hash") is None else str(data["config_hash"]),
        None if blocks is None else tuple(int(b) for b in blocks),
        tuple(entries),
    )


def certified_design(
    P,
    K,
    mu: float,
    nu: float | None = None,
    *,
    blocks: tuple[int, ...] | None = None,
    n: int | None = None,
    kind: str = "given",
    rate: float | None = None,
    name: str = "",
    status: str = "given",
) -> Design:
    """Certify a design read from a file or a config against the plant; return it as a Design.

    Args:
        P: [n, n], K: [n] or [m, n] (m inputs: ``blocks``, the canonical form's).
        mu, nu: the degrees certified (nu: Corollary 1's inequality too; None: not checked).
        blocks: the plant's canonical block lengths (None: one chain).
        n: the plant order P must have (None: not checked).
        kind, rate: what the design claims; a rate must still be met (within 1e-6 relative).
    Raises:
        CertificateError: the certificate fails, or the claimed rate is not met.
        InvalidParameterError: the shapes do not fit the plant.
    """
    P = np.asarray(P, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    if n is not None and P.shape != (n, n):
        raise InvalidParameterError(f"P is {list(P.shape)}, but the plant needs [{n}, {n}]")
    m = 1 if blocks is None or len(blocks) == 1 else len(blocks)
    if m == 1 and K.ndim == 2 and K.shape[0] != 1:
        raise InvalidParameterError(
            f"K is {list(K.shape)}, but the plant has one input: K must be [{P.shape[0]}] or "
            f"[1, {P.shape[0]}]"
        )
    what = ["finite_time", "hyperexponential"] + (["fixed_time"] if nu is not None else [])
    cert = certify(P, K, mu, nu, blocks=blocks).require(what)
    if rate is not None:
        ft = kind in FINITE_TIME_RATE_KINDS
        attained = cert.finite_time_rate if ft else cert.hyperexponential_rate
        if not attained >= rate * (1.0 - RATE_RTOL):
            raise CertificateError(
                f"certificate fails: the design claims rate {rate!r}, its certified rate is "
                f"{attained!r}"
            )
    if m == 1:
        K = K.reshape(-1)
    return Design(
        P=P,
        K=K,
        mu=cert.mu,
        rate=cert.finite_time_rate if rate is None else rate,
        rate_kind=kind,
        nu=nu,
        solver_status=status,
        certificate=cert,
        name=name or f"given P, K (certified), mu={cert.mu:g}",
    )


def stored_design(
    e: StoredDesign,
    *,
    blocks: tuple[int, ...] | None,
    n: int,
    source: str,
    nu=None,
    keep_name: bool = False,
) -> Design:
    """Certify one stored entry against the plant; errors are ConfigErrors naming it.

    ``keep_name``: the design keeps the description it was stored with (a resumed run, whose
    report must read as the uninterrupted run's), else it is named as read from ``source``.
    """
    try:
        return certified_design(
            e.P,
            e.K,
            e.mu,
            e.nu if nu is None else nu,
            blocks=blocks,
            n=n,
            kind=e.kind,
            rate=e.rate,
            name=e.name
            if keep_name
            else f"stored {e.kind} design {e.label!r} ({source}, certified again), mu={e.mu:g}",
            status=f"stored:{source}",
        )
    except HyperjaxError as exc:
        raise ConfigError(f"{source}: the stored design {e.label!r} is refused: {exc}") from None


def reused_designs(
    path: Path,
    config_hash: str,
    labels: list[str],
    *,
    blocks: tuple[int, ...] | None,
    n: int,
    nus: list[float | None],
    log,
) -> tuple[list[Design], str] | None:
    """The designs of the run being resumed (a study's stored file), certified again.

    A resumed study reuses them instead of solving its LMIs anew (the solver's last digits vary
    between machines, and a study must not mix designs). Returns (Designs, the file's text) when
    ``path`` holds the designs of this config (its hash and labels), None where there is
    nothing to reuse (missing, damaged or another config's: the caller designs again, and the
    units of other gains are not reused since they name their gains' digest).
    ``nus``: the config's nu per design (None: the stored one).

    Raises:
        ConfigError: a stored design of this config fails its certificate or shapes (exit 2).
    """
    if not path.is_file():
        return None
    try:
        stored = read_designs(path)
    except ConfigError as exc:
        log(f"resume: {exc}; solving the designs again")
        return None
    if stored.config_hash != config_hash or [e.label for e in stored.entries] != labels:
        log(f"resume: {path} holds the designs of another config; solving them again")
        return None
    designs = []
    for e, nu in zip(stored.entries, nus, strict=True):
        try:
            designs.append(
                stored_design(e, blocks=blocks, n=n, source=str(path), nu=nu, keep_name=True)
            )
        except ConfigError as exc:
            raise ConfigError(
                f"{exc}; nothing was changed. Rerun with --overwrite to design again"
            ) from None
    log(f"resume: reusing the {len(designs)} stored designs of {path} (certified again)")
    return designs, path.read_text()


def gains_digest(rows: list) -> str:
    """Digest of [label, P, K, mu, nu] per design (exact: floats by repr), named in every unit
    of work computed with those gains, so a resumed run never reuses a unit of other gains."""
    data = [[r[0], *(np.asarray(a, dtype=np.float64).tolist() for a in r[1:])] for r in rows]
    return hashlib.sha256(json.dumps(data).encode()).hexdigest()[:16]


def design_of(
    d,
    n: int,
    mu: float | None = None,
    blocks: tuple[int, ...] | None = None,
    *,
    plant: LinearPlant | None = None,
    entry: int = 0,
):
    """Return the Design of a ``design:`` section (DesignConfig) for plant order n.

    The paper's preset, a certified LMI design, the certified upgrade of a linear gain
    (``hyperjax.design.upgrade``), or a stored or given P, K certified again
    (this module); every ``hyperjax`` front door that needs gains (sweep, tune,
    worstcase) builds them here. ``mu`` picks one level of the section's mu (default: its only
    one); ``entry``: which of a stored section's designs.
    ``blocks``: the controllability indices of a plant of several inputs (the LMIs of its
    canonical form, K [m, n]); None: one chain of n (the chain, or any controllable
    single-input plant in canonical coordinates). ``plant``: the plant an upgrade's K acts on
    (u = K x; default the chain of n). Errors become ConfigError naming the section.
    """
    if mu is None:
        if len(d.mu) != 1:
            raise ConfigError(f"design: one design needs one mu, got {d.mu}")
        mu = d.mu[0]
    if d.preset == "paper" and n != 3:
        raise ConfigError(f"design: the paper's P, K are for n = 3, but the plant has n = {n}")
    if d.preset == "paper" and blocks is not None:
        raise ConfigError(
            f"design: the paper's P, K are for one chain of 3, but the plant's canonical form "
            f"has blocks {blocks}; use an LMI design (design: {{lmi: hyperexponential, ...}})"
        )
    if d.stored is not None or d.P is not None:
        if d.stored is not None:
            return stored_design(d.entries[entry], blocks=blocks, n=n, source=d.stored, nu=d.nu)
        try:
            return certified_design(d.P, d.K, mu, d.nu, blocks=blocks, n=n)
        except HyperjaxError as exc:
            raise ConfigError(f"design: the given P, K are refused: {exc}") from None
    try:
        if d.preset == "paper":
            from hyperjax.design.presets import paper_design

            return paper_design(mu)
        if d.upgrade is not None:
            from hyperjax.design.upgrade import upgrade_linear

            plant = chain(n) if plant is None else plant
            return upgrade_linear(plant.A, plant.B, d.upgrade.K, mu, radius=d.upgrade.radius)
        from hyperjax.design import lmi

        bounds = {
            "rate": d.rate,
            "max_rate": d.max_rate,
            "gain_bound": d.gain_bound,
            "cond_bound": d.cond_bound,
        }
        if d.lmi == "finite_time":
            return lmi.design_finite_time(n, mu, **bounds, blocks=blocks)
        if d.lmi == "hyperexponential":
            return lmi.design_hyperexponential(n, mu, **bounds, blocks=blocks)
        return lmi.design_hyperexponential_fixed_time(n, mu, d.nu, **bounds, blocks=blocks)
    except HyperjaxError as exc:
        raise ConfigError(f"design: {exc}") from None


__all__ = [
    "design_of",
    "gains_digest",
    "reused_designs",
    "DESIGNS_FILE",
    "DesignsFile",
    "StoredDesign",
    "certified_design",
    "design_record",
    "designs_text",
    "read_designs",
    "stored_design",
]

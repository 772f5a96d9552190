"""The paper's experiments (Figs. 1-8), measured, and a report on its claims.

``hyperjax figures configs/paper.yaml --out results/paper`` runs every experiment of the paper
with the settings in the config (the paper leaves several unstated; each choice is a config
key and is restated in the report), writes one PNG per figure, ``measurements.csv`` and
``REPORT.md``. The report states, for each figure, the paper's claim, what was measured and
whether the claim holds under each V solver. The verdicts are computed from the measurements.

Modules, in the order a run goes: ``config`` (the figures config), ``measurements`` (one run
simulated and measured), ``checks`` (the integrator and Theorem 5 along a trajectory),
``plots`` (Figs. 1-8), ``claims`` (HE/FT tables, verdicts, the claims study), ``report``
(REPORT.md) and ``study`` (``run_figures`` and the command line).
"""

# The public names, re-exported: hyperjax.studies.figures.NAME keeps working.
from hyperjax.studies.figures.checks import (  # noqa: F401
    continuous_v_check,
    guaranteed_time,
    theorem5_along,
    theorem5_conditions,
)
from hyperjax.studies.figures.claims import (  # noqa: F401
    TIE,
    claims_study,
    floor_table,
    he_over_ft,
    outer_region_rows,
    ratio_table,
    verdict,
)
from hyperjax.studies.figures.config import (  # noqa: F401
    MAX_TRACE_POINTS,
    Claims,
    Finite,
    NonNegative,
    PaperConfig,
    Positive,
    Run,
    SolverChoice,
    load_paper_config,
)
from hyperjax.studies.figures.measurements import (  # noqa: F401
    COLLAPSE_EPS,
    collapse_times,
    floor_stats,
    interval_rates,
    level_of_v,
    rate_verdict,
    simulate_run,
)
from hyperjax.studies.figures.plots import (  # noqa: F401
    compare_figure,
    example_figures,
    figure1,
)
from hyperjax.studies.figures.report import (  # noqa: F401
    frame_markdown,
    write_report,
)
from hyperjax.studies.figures.study import (  # noqa: F401
    configure_cli,
    run_cli,
    run_figures,
)

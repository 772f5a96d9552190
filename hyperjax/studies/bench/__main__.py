"""``python -m hyperjax.studies.bench``: the benchmark (and its isolated workers)."""

import sys

from hyperjax.studies.bench.cli import main

sys.exit(main())

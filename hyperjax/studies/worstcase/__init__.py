"""The worst-case study: searches over initial states, disturbances and noise (``search``),
the study that runs them with margins and accuracy exponents (``study``), and its report."""

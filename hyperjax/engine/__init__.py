"""The simulation engine: perturbation channels, sweep axes and streamed metrics composed into
one closed-loop ``lax.scan`` (``rollout``), batched and compiled once per static configuration
(``simulator``, ``batch``)."""

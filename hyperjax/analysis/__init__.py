"""What is computed from rollouts rather than inside them: rate classification and fits,
gradients of objectives, robustness margins and the independent numpy reference rollout."""

"""Design time (numpy and cvxpy, never under jit): the LMI designs, their independent
certificates, the paper's shipped gains and the numerical Lyapunov-decrease checks."""

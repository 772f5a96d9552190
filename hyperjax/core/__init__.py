"""The mathematics of one loop, pure and un-jitted: the plant and its canonical form, the
dilation and implicit Lyapunov functions, the V solvers and the controller families.

Nothing here knows of perturbations, batches or files; every layer above builds on it.
"""

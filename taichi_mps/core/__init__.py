"""Core physics: the particle state and geometry, the neighbour grid, the MPS operators, the
pressure solver and the solver whose step() calls the stages in order. Imports only taichi_mps.case."""

"""The lattice distributed over MPI ranks (issue 12): node partition, local parts, ghost exchange, distributed
force evaluation and explicit solver for lattice-only scenes. Units: N, mm, s, tonne."""

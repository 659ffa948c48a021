"""gmsh builders of the elastic FE regions (thin wrappers of :mod:`csl_fem.fe.gmsh_builders`)."""

"""Particle kinds."""

FLUID = 0  #: moves with the flow, pressure solved unless on the free surface
WALL = 1   #: first boundary layers facing the fluid, pressure solved
DUMMY = 2  #: outer boundary layers: count in number density and F, no pressure

NAMES = {FLUID: "fluid", WALL: "wall", DUMMY: "dummy"}

"""Symbolic CasADi models only: no numbers baked in, no imports from control, allocation,
simulation or cli."""

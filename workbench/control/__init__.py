"""Virtual controllers of Section 3.2, derived from the symbolic model by automatic differentiation."""

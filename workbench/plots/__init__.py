"""Figures. Plots read results and compute nothing; the library never imports this package."""

"""Control allocation, Sections 2.2, 3.3 and 3.5: turn the n+2 virtual inputs ν into n·M inputs u."""

from workbench.allocation.pseudo_inverse import pseudo_inverse, pseudo_inverse_symbolic
from workbench.allocation.saturated import AllocationResult, SaturatedAllocator

__all__ = ["pseudo_inverse", "pseudo_inverse_symbolic", "SaturatedAllocator", "AllocationResult"]

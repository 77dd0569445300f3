"""Frozen, validated settings: TOML scenarios, ``--set`` overrides and a safe expression parser."""

"""DMDc model discovery as deterministic step components (docs/dmdc.md)."""

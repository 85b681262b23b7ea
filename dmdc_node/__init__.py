"""DMDc model discovery as deterministic step components (docs/dmdc.md).

Kept import-free so that `rt_target.config.scenario` can read `dmdc_node.options` cheaply.
"""

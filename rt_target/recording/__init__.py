"""Recording a run to MCAP, live Rerun views, TET histograms and replay."""

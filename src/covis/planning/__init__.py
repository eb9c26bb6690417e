"""covis.planning."""

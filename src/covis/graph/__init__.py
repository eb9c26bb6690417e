"""covis.graph."""
